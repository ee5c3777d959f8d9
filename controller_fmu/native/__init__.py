"""The native backend: FMUs whose models and FMI 2.0 layer are C (no Python at run time).

``src/`` holds the C sources (the controller, the plants, the generic FMI 2.0
co-simulation layer ``fmi2_cosim.c`` over the model interface ``hs_model.h``, whose
value-reference layout :mod:`.vrmap` generates), :mod:`.build` compiles them into one library per platform,
and :mod:`.export` writes native FMUs (:func:`.export.build_native_fmu`) from the same
settings and interface tables as the python backend.
"""
