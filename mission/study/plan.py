"""Trade-study planning: every grid point checked, keyed and given its noise σ before anything runs.

:func:`plan_study` plans each distinct forward spec (:mod:`mission.study.forward`) once with
:func:`mission.campaign.planner.plan_campaign`, and gives each point its per-pixel noise σ from the
link budget or the target SNR (:func:`point_sigma`, the planner's conventions). The
:class:`StudyPlan` orders the points by forward key, so that points sharing a noise-free
forward product run together.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from mission.campaign.spec import CampaignSpec
from .forward import Geometry, forward_key, forward_spec
from .spec import StudySpec

PC_M = 3.0856775814913673e16
MOON_DISTANCE_M = 3.844e8


@dataclass(frozen=True)
class PointPlan:
    """One grid point: where it is, which forward product it reads, and its noise."""

    flat: int
    index: tuple
    forward_key: str
    sigma: float
    seed: int


@dataclass
class StudyPlan:
    """The checked grid: every point planned before anything is submitted."""

    study: StudySpec
    study_hash: str
    points: list
    geometries: dict
    _plans: collections.OrderedDict = field(default_factory=collections.OrderedDict, repr=False)

    @property
    def shape(self) -> tuple:
        return self.study.shape

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def forward_keys(self) -> list:
        return list(self.geometries)

    def campaign_plan(self, key: str):
        """The (re-)planned forward campaign of ``key`` (a small LRU: points run in key order)."""
        from mission.campaign.planner import plan_campaign

        if key not in self._plans:
            self._plans[key] = plan_campaign(self.geometries[key].spec)
            while len(self._plans) > 4:
                self._plans.popitem(last=False)
        return self._plans[key]

    def describe(self) -> list[str]:
        s = self.study
        dims = ", ".join(f"{n} ({len(v)})" for n, v in s.dims())
        lines = [f"study {s.name!r}: {self.n_points} campaigns on a grid {dims}; hash {self.study_hash[:12]}",
                 f"{len(self.geometries)} noise-free forward product(s) shared by the points "
                 f"({self.n_points / max(1, len(self.geometries)):.1f} points each)"]
        for g in self.geometries.values():
            lines.append(f"  forward {g.key[:12]}: {g.n_blocks} blocks, {g.n_phase} phase bins, lmax {g.lmax}, "
                         f"{'mirror-ambiguous' if g.mirror else 'no mirror ambiguity'}")
        sig = np.array([p.sigma for p in self.points])
        lines.append(f"noise sigma per pixel: {sig.min():.3g} .. {sig.max():.3g} (power units)")
        return lines


def _distance_m(spec: CampaignSpec) -> float | None:
    t = spec.target
    if t.distance is not None:
        return t.distance * PC_M
    if t.name is not None:
        from mission.catalogs import get_target

        return float(get_target(t.name).distance.to_value("m"))
    return None


def _sefd_jy(spec: CampaignSpec) -> float:
    """SEFD [Jy]: the telescope's receiver band holding observation.f0 (validated by the spec), a network's
    first site's (its band and override), or observer.sefd."""
    if spec.observer.network:  # a network: the first site's (block_weights scales the others' noise to it)
        return float(spec.observer.sites()[0].receiver(spec.observation.f0)[1])
    tel = spec.observer.resolved_telescope()
    if tel is not None:
        return float(tel.sefd_at(spec.observation.f0, field="observation.f0").to_value("Jy"))
    return float(spec.observer.sefd)


def point_sigma(spec: CampaignSpec, geom: Geometry) -> float:
    """Per-pixel noise σ of every block of campaign ``spec`` [power units].

    The planner's conventions (``mission.campaign.planner``): target SNR → σ = reference peak / SNR;
    link budget → :func:`workers.linkbudget.pixel_noise_sigma` with the telescope's (or the
    observer's) SEFD, the target distance (Earth–Moon for a Moon observer), the EIRP per
    unit source power, the channel width and the time step.
    """
    n = spec.noise
    if n.kind == "snr":
        return float(geom.reference_peak / n.snr)
    if n.kind != "link_budget":
        raise ValueError(f"noise.kind: a study needs 'link_budget' or 'snr', got {n.kind!r}")
    from workers.blocks import cached_catalog
    from workers.linkbudget import pixel_noise_sigma

    if n.eirp_per_person is not None:
        unit_w = n.eirp_per_person
    else:
        unit_w = n.eirp_total / cached_catalog(spec.transmitters.catalog_spec(),
                                               spec.transmitters.min_population).total_power
    dist = MOON_DISTANCE_M if spec.observer.kind == "moon" else _distance_m(spec)
    return float(pixel_noise_sigma(_sefd_jy(spec), dist, unit_w, geom.channel_width * geom.f0_hz,
                                   geom.time_step, n.npol))


def _geometry(key: str, fspec: CampaignSpec, plan, needs_peak: bool) -> Geometry:
    n_phase = max(8, int(round(plan.fold_period_s / plan.time_step)))
    tilt = float(np.mean(np.concatenate([b.tilt for b in plan.blocks])))
    az = float(np.mean(np.concatenate([b.azimuth for b in plan.blocks])))
    peak = None
    if needs_peak:
        from mission.campaign.planner import reference_peak

        peak = reference_peak(plan)
    blocks_s = tuple(float(b.n_time * plan.time_step) for b in plan.blocks)
    return Geometry(key, fspec, plan.n_blocks, n_phase, fspec.inversion.lmax, plan.time_step, plan.rest.step,
                    plan.f0_hz, abs(math.sin(tilt) * math.cos(az)) < 1e-9, peak, sum(blocks_s), blocks_s)


def plan_study(study: StudySpec) -> StudyPlan:
    """Check and plan every grid point (nothing is submitted).

    Each distinct forward spec is planned once with :func:`mission.campaign.planner.plan_campaign`
    (which raises :class:`~mission.campaign.planner.PlanError` for a target that never rises, a
    campaign with no observable time, ...); each point then only needs its noise σ. A
    1,000-point study with a few forward products plans in seconds.
    """
    from mission.campaign.planner import PlanError, plan_campaign

    geoms: dict[str, Geometry] = {}
    by_fspec: dict[str, str] = {}
    points = []
    for flat, idx in study.iter_points():
        spec = study.point_spec(idx)
        fspec = forward_spec(spec)
        fhash = fspec.spec_hash()
        key = by_fspec.get(fhash)
        if key is None:
            key = forward_key(fspec)
            by_fspec[fhash] = key
            if key not in geoms:
                try:
                    plan = plan_campaign(fspec)
                except PlanError as exc:
                    labels = ", ".join(f"{k}={v!r}" for k, v in study.labels(idx).items() if k != "seed")
                    raise PlanError(f"grid point ({labels}): {exc}") from None
                geoms[key] = _geometry(key, fspec, plan, study.base.noise.kind == "snr")
        points.append(PointPlan(flat, idx, key, point_sigma(spec, geoms[key]), spec.seed))
    points.sort(key=lambda p: (p.forward_key, p.flat))  # points sharing a product run together
    return StudyPlan(study, study.spec_hash(), points, geoms)
