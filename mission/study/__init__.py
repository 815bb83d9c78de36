"""Trade studies: a base campaign swept over axes, every grid point a campaign run and scored on Dask.

One module per job, in dependency order (none imports a later one):

:mod:`~mission.study.spec`
    the study specification (pydantic models; JSON Schema ``schemas/study.schema.json``);
:mod:`~mission.study.forward`
    the noise-free forward products shared by grid points: their key, Dask tasks and store groups;
:mod:`~mission.study.plan`
    planning: every point checked, keyed and given its noise σ before anything is submitted;
:mod:`~mission.study.store`
    the study store: zarr layout, template, resume (``done``), the client's writes;
:mod:`~mission.study.point`
    one grid point (a Dask task): noise, posterior, map-quality metrics;
:mod:`~mission.study.run`
    the run: a bounded submission window on a Dask client;
:mod:`~mission.study.report`
    reading a store: summary rows, CSV, minimum EIRP;
:mod:`~mission.study.answer`
    the planner's answer: bracketed minimum nights and EIRP, and the noise-free ceiling;
:mod:`~mission.study.plots`
    the report's figures (imported on demand, not re-exported).

This package re-exports their public names.
"""
from .answer import answer, answer_lines, axis_display, requirement
from .forward import (CEILING_METRICS, FORWARD_VERSION, ForwardProduct, Geometry, complete_forward_keys, forward_block_task, forward_ceilings,
                      forward_info, forward_key, forward_spec, forward_task, load_forward, sum_partials_task, write_forward)
from .plan import MOON_DISTANCE_M, PC_M, PointPlan, StudyPlan, plan_study, point_sigma
from .point import point_task, solve_point, stacked_noise
from .report import eirp_axis, min_eirp, open_study, summary_rows, write_csv
from .run import StudyCancelled, StudyRunResult, run_study
from .spec import (AXES, AXIS_UNITS, MAX_POINTS, QUANTITY_AXES, MetricsSpec, OutputSpec, StudyAxes, StudySpec, axis_label,
                   example_study, load_study)
from .store import METRIC_ATTRS, POINT_VARS, PRODUCT, prepare_study_store, study_dataset, summarize_store

__all__ = [
    # spec (formerly mission/study.py)
    "AXES", "AXIS_UNITS", "MAX_POINTS", "QUANTITY_AXES", "MetricsSpec", "OutputSpec", "StudyAxes", "StudySpec", "axis_label",
    "example_study", "load_study",
    # forward products, planning, store, points, run, report (formerly mission/study_runner.py)
    "answer", "answer_lines", "axis_display", "requirement",
    "CEILING_METRICS", "FORWARD_VERSION", "ForwardProduct", "forward_ceilings", "Geometry", "complete_forward_keys", "forward_block_task", "forward_info",
    "forward_key", "forward_spec", "forward_task", "load_forward", "sum_partials_task", "write_forward",
    "MOON_DISTANCE_M", "PC_M", "PointPlan", "StudyPlan", "plan_study", "point_sigma",
    "METRIC_ATTRS", "POINT_VARS", "PRODUCT", "prepare_study_store", "study_dataset", "summarize_store",
    "point_task", "solve_point", "stacked_noise",
    "StudyCancelled", "StudyRunResult", "run_study",
    "eirp_axis", "min_eirp", "open_study", "summary_rows", "write_csv",
]
