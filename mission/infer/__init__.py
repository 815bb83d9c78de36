"""Infer the host planet (period, Doppler span, inclination, radius) from a store (issue 8).

:mod:`.inputs` reads a campaign store or a spectrogram product into rest-frame rows;
:func:`infer_product` runs :func:`workers.inference.infer_planet` on them; :mod:`.report`
gives the results in the spec's field names and units. May import :mod:`workers` only.
"""
from __future__ import annotations

from .inputs import InferenceInputs, load_inputs
from .report import FIELDS, estimates_dict, plot_inference, report_lines, result_json

#: default map degree of the inference (capped by the time-bin Nyquist limit and the channels)
DEFAULT_LMAX = 20

__all__ = ["DEFAULT_LMAX", "FIELDS", "InferenceInputs", "estimates_dict", "infer_product", "load_inputs",
           "plot_inference", "report_lines", "result_json"]


def infer_product(path, *, period_s: float | None = None, lmax: int | None = None, seed: int = 0,
                  injections="auto", on_phase=None, on_progress=None):
    """Infer the host planet from a store: (PlanetInference, InferenceInputs).

    ``period_s`` [s] fixes the rotation period (needed for data spanning < 2 rotations);
    ``lmax`` defaults to :data:`DEFAULT_LMAX` (Moon stores: the spec's inversion degree, as each
    geometry node costs a kernel), capped by what the sampling resolves. ``injections``: K ≥ 4
    (or ``"auto"``: 16 where an edge/tilt temperature exceeds 10; 0: off) widens the intervals to the estimator's spread over K injections at the estimate
    (:mod:`workers.inference.injections`); ``on_progress(k, K)`` after each.
    """
    from workers.inference import infer_planet

    say = on_phase or (lambda name: None)
    say("read")
    inp = load_inputs(path)
    say("infer")
    default = DEFAULT_LMAX
    if inp.rows.axis_known and inp.lmax_hint:  # one kernel per geometry node: keep the spec's degree
        default = int(inp.lmax_hint)
    result = infer_planet(inp.rows, inp.model, lmax, period=period_s, seed=seed, default_lmax=default,
                          injections=injections, on_progress=on_progress)
    return result, inp
