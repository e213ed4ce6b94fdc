# Thesis flight in moderate Milspec turbulence on top of the steady wind.
base: thesis_orbit.yaml
name: turbulence
description: Thesis flight in moderate turbulence
wind:
  turbulence: {type: milspec, severity: moderate}   # W20 = 30 kt (MIL-F-8785C moderate)
