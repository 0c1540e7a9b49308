"""Which refiner acts (paper App. A.4.1): the stage estimator, the route gate in front of the refiners, the
estimator-routed reference that Stage II and the deployed policy query, and ``torl-stage`` with its samples."""
