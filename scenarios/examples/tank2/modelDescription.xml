<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Tank2"
  guid="{6d3c1e0a-7f0b-4c55-9a41-2b8f3f0e7a11}"
  description="Two coupled tanks, continuous time, explicit Euler over each communication step"
  generationTool="hand-written C (scenarios/examples/tank2)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="Tank2"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    canBeInstantiatedOnlyOncePerProcess="false">
    <SourceFiles>
      <File name="tank2.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="400.0" stepSize="0.1"/>
  <ModelVariables>
    <!-- the value references are those of tank2.c -->
    <ScalarVariable name="pump1" valueReference="0" causality="input" variability="continuous" description="inflow of pump 1 (per unit k1)">
      <Real start="0.0"/>
    </ScalarVariable>
    <ScalarVariable name="pump2" valueReference="1" causality="input" variability="continuous" description="inflow of pump 2 (per unit k2)">
      <Real start="0.0"/>
    </ScalarVariable>
    <ScalarVariable name="h1" valueReference="2" causality="output" variability="continuous" initial="calculated" description="level of tank 1">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="h2" valueReference="3" causality="output" variability="continuous" initial="calculated" description="level of tank 2">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="A1" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="cross-section of tank 1">
      <Real start="5.0" unit="m2"/>
    </ScalarVariable>
    <ScalarVariable name="A2" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="cross-section of tank 2">
      <Real start="6.0" unit="m2"/>
    </ScalarVariable>
    <ScalarVariable name="k1" valueReference="6" causality="parameter" variability="fixed" initial="exact" description="pump 1 gain">
      <Real start="1.0" unit="m3/s"/>
    </ScalarVariable>
    <ScalarVariable name="k2" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="pump 2 gain">
      <Real start="1.0" unit="m3/s"/>
    </ScalarVariable>
    <ScalarVariable name="c" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="coupling conductance between the tanks">
      <Real start="0.3"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
