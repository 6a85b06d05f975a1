# Scenario suite (tests/test_scenarios_plan.py, test_scenarios_flight.py): the default model, no key changed.
/**:
  ros__parameters: {}
