<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Tank2FMI3"
  instantiationToken="{2f61c0d4-8e5b-4b7a-9d3e-5a0c7e41b2f9}"
  description="Two coupled tanks (Tank2 with array variables), continuous time, explicit Euler over each communication step"
  generationTool="hand-written C (scenarios/examples/tank2_fmi3)"
  variableNamingConvention="flat">
  <CoSimulation
    modelIdentifier="Tank2FMI3"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="false"
    canSerializeFMUState="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    hasEventMode="false"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="calls refused, the overflow"/>
    <Category name="logStatusDiscard" description="steps refused (non-finite inputs)"/>
    <Category name="logEvents" description="the overflow that ends the simulation"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="400.0" stepSize="0.1"/>
  <ModelVariables>
    <!-- the value references are those of tank2_fmi3.c -->
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s" description="simulation time"/>
    <Float64 name="pump" valueReference="1" causality="input" variability="continuous" start="0.0 0.0" description="inflows of the pumps (per unit k)">
      <Dimension start="2"/>
    </Float64>
    <Float64 name="h" valueReference="2" causality="output" variability="continuous" initial="calculated" unit="m" description="levels of the tanks">
      <Dimension start="2"/>
    </Float64>
    <Float64 name="A" valueReference="3" causality="parameter" variability="fixed" initial="exact" start="5.0 6.0" unit="m2" description="cross-sections of the tanks">
      <Dimension start="2"/>
    </Float64>
    <Float64 name="k" valueReference="4" causality="parameter" variability="fixed" initial="exact" start="1.0 1.0" unit="m3/s" description="pump gains">
      <Dimension start="2"/>
    </Float64>
    <Float64 name="c" valueReference="5" causality="parameter" variability="fixed" initial="exact" start="0.3" description="coupling conductance between the tanks"/>
    <Float64 name="h_max" valueReference="6" causality="parameter" variability="fixed" initial="exact" start="100.0" unit="m" description="overflow level: a level above it is fmi3Error (or ends the simulation)"/>
    <Boolean name="terminate_on_overflow" valueReference="7" causality="parameter" variability="fixed" initial="exact" start="false" description="an overflow completes the step with terminateSimulation instead of fmi3Error"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
