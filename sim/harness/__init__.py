"""The harness: what only a simulation has (the truth, scoring, tolerance rules, experiments).

Nothing in the flight system (vehicle, sensors, link, ground station, estimators) imports it."""
