"""Campaign: spec, planner, ephemeris, runner, stacking, mapping and products."""
