r"""Host-planet inference from a rotational-Doppler spectrogram: period, Doppler span, axis, radius.

The paper notes that Ω "can be obtained from the periodicity of the dynamic spectrum itself"
and B "from the dynamic spectrum itself as the maximum frequency shift" (Sec. 3). This package
does both, and adds the axis inclination and the radius, each with an uncertainty, by
treating the regularized inversion's Bayesian evidence (:mod:`workers.inversion.regularized`)
as the likelihood of the non-linear planet parameters. Kernels are pure: inputs are
Doppler-corrected rest-frame rows with absolute times (:class:`RestFrameRows`); stores are read
in :mod:`mission.infer`. This ``__init__`` only re-exports the public names of the modules.

Parameters and what the data see
--------------------------------
Only the axis' component toward the observer enters the spectrogram: ξ and u of every
surface point depend on the axis (θ, φ) through s = sin θ cos φ = sin(sub-observer latitude)
and through a phase offset β = atan2(sin φ, cos θ cos φ) that a longitude shift of the map
absorbs (:func:`workers.geometry.track`; rotating the axis about the line of sight changes
neither ξ nor v_los). The map mirrored in the equator with s → −s gives the same data, so only
|sub-observer latitude| is observable. For an unknown (fixed) axis the inferred ``tilt`` is
therefore θ at φ = 0, which equals |sub-observer latitude|. When the axis is known per sample
(Earth seen from the Moon: ``RestFrameRows.azimuth``/``tilt`` and ``known_phase`` from the
planner), it is used as given and only the period and the Doppler span are inferred.

The largest offset the observer can see is the *edge* e = b cos β_obs (β_obs the
sub-observer latitude; derivation in :mod:`.edge`), so R = c B_Hz/(f0 Ω cos β_obs). The
evidence is evaluated on (P, e, β_obs) because the edge is what the data pin down directly and
it is nearly uncorrelated with the inclination; b = e/cos β_obs and R follow.

Method, one module per step
---------------------------
0. :mod:`.rows` — the input rows (:class:`RestFrameRows`) and :func:`blas_threads`.
1. **Period**, :mod:`.periodogram` (:func:`harmonic_periodogram`; :class:`PeriodNotFound` for
   less than two rotations).
2. **Edge**, :mod:`.edge` (:func:`edge_estimate`): a starting value only.
3. **Evidence**, :mod:`.evidence` (:class:`EvidenceModel`), on the kernels of
   :mod:`.kernel_family` (:class:`KernelFamily`: K̃_lm,j for any b from one tabulation).
4. **Maximisation and curves**, :mod:`.scans` (bracketing + bounded Brent, profiles).
5. **Calibration**, :mod:`.calibration` (structure above l_max: residual temperatures).
6. **Intervals**, :mod:`.intervals` (:class:`Curve`, :class:`Estimate`, shortest / HPD intervals).
7. **Injections**, :mod:`.injections` (where an edge/tilt temperature exceeds 2 or the tilt's 95 %
   interval reaches 60°, the near pole-on geometry where tilt, span and radius are degenerate:
   the estimator's spread over city-like maps injected at the estimate widens the edge, span,
   radius and tilt intervals).

:mod:`.driver` (:func:`infer_planet` → :class:`PlanetInference`) runs the steps in order.
Imports go one way only: rows → periodogram, edge, evidence (← kernel_family) → driver
(← scans, calibration, intervals, injections); injections imports intervals and rows only (the
driver hands it the estimator); kernel_family, scans, calibration and intervals import no sibling.

Limits. The evidence models a map of degree ≤ l_max; the structure above it (point-like
cities) is not white noise. :mod:`.calibration` measures from the residual how much it
inflates each parameter's spread (the temperature T, the sandwich ratio) and the curves are
divided by it. That covers the spread but not the shift of the maximum: at SNR 10 (T 2–7) the
tilt still held the truth in only 9 of 12 city injections at 95 %, so injections run there too
(12/12; issue 25). Where T is in the hundreds
(SNR 100, l_max 5) the unmodelled structure moves the maximum itself (tilt by 10–30°, edge inward
by up to 0.8 channel); there ``injections="auto"`` widens the intervals to the estimator's spread
over injected city-like maps (:mod:`.injections`), which restores coverage of the Doppler span,
radius and tilt; the edge still under-covers (16/24 at 95 %; figures in the README). The emission edge is the edge of the *emission*:
with no transmitter on the equator it sits inside bκ (cities: −0.06 %).

Units: SI and radians throughout (times [s], offsets fractional, radius [m]).
"""
from .driver import COARSE_LATITUDES_DEG, MAX_LATITUDE, PlanetInference, infer_planet
from .edge import UnresolvedBand, check_edge_resolved, edge_estimate
from .evidence import KERNEL_NODE_SPACING, EvidenceModel
from .intervals import Curve, Estimate, hpd_interval, shortest_interval
from .kernel_family import KernelFamily
from .periodogram import PeriodNotFound, Periodogram, harmonic_periodogram
from .rows import RestFrameRows, blas_threads

__all__ = ["RestFrameRows", "Periodogram", "PeriodNotFound", "Estimate", "Curve", "PlanetInference",
           "EvidenceModel", "KernelFamily", "harmonic_periodogram", "edge_estimate", "infer_planet",
           "UnresolvedBand", "check_edge_resolved",
           "shortest_interval", "hpd_interval", "blas_threads",
           "KERNEL_NODE_SPACING", "COARSE_LATITUDES_DEG", "MAX_LATITUDE"]
