"""Trade studies: a base campaign swept over axes, every grid point run and scored on Dask.

The package re-exports the public names of its modules:

:mod:`~mission.study.spec`
    the study specification (pydantic models, JSON Schema ``schemas/study.schema.json``);
:mod:`~mission.study.forward`
    planning, the noise-free forward products shared by grid points, per-point scoring, the
    study store, the bounded Dask run and the report readers.
"""
from .forward import (FORWARD_VERSION, METRIC_ATTRS, MOON_DISTANCE_M, PC_M, POINT_VARS, PRODUCT, ForwardProduct,
                      Geometry, PointPlan, StudyCancelled, StudyPlan, StudyRunResult, complete_forward_keys, eirp_axis,
                      forward_block_task, forward_info, forward_key, forward_spec, forward_task, load_forward, min_eirp,
                      open_study, plan_study, point_sigma, point_task, prepare_study_store, run_study, solve_point,
                      stacked_noise, study_dataset, sum_partials_task, summarize_store, summary_rows, write_csv,
                      write_forward)
from .spec import (AXES, AXIS_UNITS, MAX_POINTS, MetricsSpec, OutputSpec, StudyAxes, StudySpec, axis_label,
                   example_study, load_study)

__all__ = [
    # spec
    "AXES", "AXIS_UNITS", "MAX_POINTS", "MetricsSpec", "OutputSpec", "StudyAxes", "StudySpec", "axis_label",
    "example_study", "load_study",
    # runner
    "FORWARD_VERSION", "METRIC_ATTRS", "MOON_DISTANCE_M", "PC_M", "POINT_VARS", "PRODUCT", "ForwardProduct",
    "Geometry", "PointPlan", "StudyCancelled", "StudyPlan", "StudyRunResult", "complete_forward_keys", "eirp_axis",
    "forward_block_task", "forward_info", "forward_key", "forward_spec", "forward_task", "load_forward", "min_eirp",
    "open_study", "plan_study", "point_sigma", "point_task", "prepare_study_store", "run_study", "solve_point",
    "stacked_noise", "study_dataset", "sum_partials_task", "summarize_store", "summary_rows", "write_csv",
    "write_forward",
]
