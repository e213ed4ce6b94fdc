# Thesis flight in moderate Milspec turbulence on top of the steady wind.
base: thesis_orbit.yaml
name: turbulence
description: Thesis flight in moderate turbulence
wind:
  turbulence: {type: milspec, severity: moderate, windspeed_20ft_mps: 7.5}
