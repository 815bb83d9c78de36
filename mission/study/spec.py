"""Trade-study specification: a base campaign plus the axes to sweep (pydantic v2, JSON Schema).

A study answers "which telescope, how many nights and which EIRP recover a map of a given
quality for a given target?". It is a :class:`~mission.campaign.spec.CampaignSpec` (``base``) and a
set of axes (:class:`StudyAxes`); every point of their Cartesian product is one campaign
(:meth:`StudySpec.point_spec`). Axis values use the same units and quantity strings as the
campaign fields they set:

=================== ============================================ =========================
axis                sets                                          values
=================== ============================================ =========================
``telescope``       ``observer.telescope``                        catalogue names or telescopes
``network``         ``observer.network`` (ground; clears telescope) lists of names or site entries
``target``          ``target.name``                               catalogue target names
``distance``        ``target.distance``                           [pc] (``"10 lyr"`` accepted)
``nights``          ``observation.nights``                        ground: nights; else blocks
``eirp_per_person`` ``noise.eirp_per_person`` (clears eirp_total) [W per unit source power]
``eirp_total``      ``noise.eirp_total`` (clears eirp_per_person) [W]
``tilt``            ``target.planet.tilt``                        [deg]
``lmax``            ``inversion.lmax``                            integers (the map's band limit)
``emission``        ``emission.model``                            horizon | gaussian | delta
``seed``            ``seed`` (noise replicates)                   integers
=================== ============================================ =========================

``replicates: N`` is shorthand for ``axes.seed = [base.seed, …, base.seed + N − 1]``. The
grid's dimensions are the swept axes in the order above, then ``replicate`` (always present,
length 1 when no seed is swept): the study store has one dimension per swept axis.

Validation happens before anything runs: every single axis value is applied to ``base`` and
validated as a campaign, so an error names its field path (``axes.telescope.1: unknown
telescope 'Foo' ...``). The JSON Schema is ``schemas/study.schema.json``
(``python -m mission.schemas``).
"""
from __future__ import annotations

import collections
import hashlib
import itertools
import json
import math
from typing import Annotated, Any, Iterator, Literal, Union

from pydantic import Field, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from mission.campaign.spec import (MAX_SITES, Q, Name, SCHEMA_VERSION, SIDEREAL_DAY_H, CampaignSpec, EmissionSpec, InversionSpec, NoiseSpec, ObservationSpec,
                   ObserverSpec, PlanetSpec, SiteSpec, TargetSpec, TelescopeSpec, _Model)

#: axis names in grid order (``replicate``, from ``seed``, is always the last dimension)
AXES = ("telescope", "network", "target", "distance", "nights", "eirp_per_person", "eirp_total", "tilt", "lmax", "emission",
        "seed")
#: units of the numeric axes (stored as the ``units`` attribute of the study store's coordinates)
AXIS_UNITS = {"telescope": "1", "network": "1", "target": "1", "distance": "pc", "nights": "1", "eirp_per_person": "W",
              "eirp_total": "W", "tilt": "deg", "lmax": "1", "emission": "1", "seed": "1"}
#: numeric axes whose values may be given with units (the unit of the first string is kept for printing)
QUANTITY_AXES = ("distance", "eirp_per_person", "eirp_total", "tilt")
#: largest grid a study may have (plannable in memory; see mission.study.run for execution)
MAX_POINTS = 100_000

_Nights = Annotated[int, Field(ge=1, le=3650)]
_Seed = Annotated[int, Field(ge=0, le=2**63 - 1)]


def _axis(description: str):
    return Field(None, min_length=1, max_length=10_000, description=description)


def raw_grid_points(data) -> int | None:
    """Grid points of a study spec as submitted (a mapping, before validation): the product of
    its list-valued axes' lengths and the replicates (``axes.seed`` or ``replicates``), or None
    when ``data`` is not a mapping. Cheap, so size limits come before any per-value work."""
    if not isinstance(data, dict):
        return None
    axes = data.get("axes") if isinstance(data.get("axes"), dict) else {}
    n = 1
    for name, values in axes.items():
        if name != "units" and isinstance(values, (list, tuple)):
            n *= max(1, len(values))
    replicates = data.get("replicates")
    if "seed" not in axes and isinstance(replicates, int) and not isinstance(replicates, bool) and replicates > 1:
        n *= replicates
    return n


def axis_label(name: str, value) -> Any:
    """A printable, hashable label of one axis value (a telescope's name, a number, a network's
    sites joined by ``+``: ``SKA1-Mid+GBT``, ...)."""
    if isinstance(value, (list, tuple)):
        return "+".join(str(axis_label(name, v)) for v in value)
    if isinstance(value, SiteSpec):
        value = value.telescope
    if isinstance(value, dict) and "telescope" in value:
        value = value["telescope"]
    if isinstance(value, TelescopeSpec):
        return value.name
    if isinstance(value, dict) and "name" in value:
        return value["name"]
    return value


def _apply(data: dict, axis: str, value) -> dict:
    """Set one axis value in a campaign dict (``CampaignSpec.model_dump(mode='json')``)."""
    if isinstance(value, TelescopeSpec):
        value = value.model_dump(mode="json")
    if axis == "telescope":
        data["observer"]["telescope"] = value
        data["observer"]["network"] = None
    elif axis == "network":  # a network of sites: names become site entries {telescope: name}
        data["observer"]["network"] = [s.model_dump(mode="json") if isinstance(s, SiteSpec)
                                       else {"telescope": s.model_dump(mode="json") if isinstance(s, TelescopeSpec)
                                             else s} for s in value]
        data["observer"]["telescope"] = None
    elif axis == "target":
        data["target"]["name"] = value
    elif axis == "distance":
        data["target"]["distance"] = value
    elif axis == "nights":
        data["observation"]["nights"] = value
    elif axis in ("eirp_per_person", "eirp_total"):
        other = "eirp_total" if axis == "eirp_per_person" else "eirp_per_person"
        data["noise"][axis], data["noise"][other] = value, None
    elif axis == "tilt":
        data["target"]["planet"]["tilt"] = value
    elif axis == "lmax":
        data["inversion"]["lmax"] = value
    elif axis == "emission":
        data["emission"]["model"] = value
    elif axis in ("seed", "replicate"):
        data["seed"] = value
    else:
        raise ValueError(f"axis: unknown axis {axis!r}; one of {AXES}")
    return data


def _raise(errors: list, title: str) -> None:
    if errors:
        raise ValidationError.from_exception_data(title, [
            InitErrorDetails(type=PydanticCustomError("study", msg), loc=loc, input=None) for loc, msg in errors])


class StudyAxes(_Model):
    """Values to sweep; an axis left out (null) keeps the base campaign's value."""

    telescope: list[Union[str, TelescopeSpec]] | None = _axis(
        "catalogue telescope names (see `technomap telescopes`) or user-defined telescopes; the SEFD enters the "
        "link budget (ground observers also take their site and elevation limit)")
    network: list[Annotated[list[Union[str, SiteSpec]], Field(min_length=1, max_length=MAX_SITES)]] | None = _axis(
        "ground networks, each a list of sites (catalogue telescope names or observer.network site entries); each "
        "value sets observer.network (a one-name list is a network of one); exclusive with telescope")
    target: list[str] | None = _axis("catalogue target names (see `technomap targets`); exclusive with distance")
    distance: list[Q("pc", "target distance", gt=0, le=1e6)] | None = _axis("target distances; exclusive with target")
    nights: list[_Nights] | None = _axis("observation.nights values (ground: nights; moon/distant: blocks)")
    eirp_per_person: list[Q("W", "EIRP per unit source power", gt=0)] | None = _axis(
        "noise.eirp_per_person values (needs base.noise.kind 'link_budget')")
    eirp_total: list[Q("W", "total EIRP of all transmitters", gt=0)] | None = _axis(
        "noise.eirp_total values (needs base.noise.kind 'link_budget'); exclusive with eirp_per_person")
    tilt: list[Q("deg", "axis polar angle θ", ge=0, le=180)] | None = _axis("target.planet.tilt values")
    lmax: list[Annotated[int, Field(ge=1, le=60)]] | None = _axis(
        "inversion.lmax values: the band limit sets the noise-free quality ceiling as well as the noise per mode")
    emission: list[Literal["horizon", "gaussian", "delta"]] | None = _axis("emission.model values")
    seed: list[_Seed] | None = _axis("noise seeds (replicates); or use the study's 'replicates'")
    units: dict[Literal["distance", "eirp_per_person", "eirp_total", "tilt"], str] = Field(
        default_factory=dict, description="units the report prints each quantity axis in (default: the unit of the "
                                          "axis's first value when given as a string, e.g. '10 lyr' -> lyr; otherwise "
                                          "the axis unit pc, W or deg)")

    @model_validator(mode="before")
    @classmethod
    def _remember_units(cls, data):
        """Keep the unit the spec wrote (``"10 lyr"`` → ``lyr``) so the report prints values in it."""
        if not isinstance(data, dict):
            return data
        units = dict(data.get("units") or {})
        for name in QUANTITY_AXES:
            vals = data.get(name)
            if name in units or not isinstance(vals, list) or not vals or not isinstance(vals[0], str):
                continue
            try:
                import astropy.units as u

                q = u.Quantity(vals[0].strip())
                if q.unit != u.dimensionless_unscaled:
                    units[name] = q.unit.to_string()
            except (TypeError, ValueError):
                pass  # the field validator reports the bad value
        return {**data, "units": units} if units else data

    @model_validator(mode="after")
    def _exclusive_and_unique(self):
        errors = []
        for a, b in (("target", "distance"), ("eirp_per_person", "eirp_total"), ("telescope", "network")):
            if getattr(self, a) is not None and getattr(self, b) is not None:
                errors.append(((b,), f"sweep either '{a}' or '{b}', not both"))
        for name in AXES:
            vals = getattr(self, name)
            if vals is None:
                continue
            counts = collections.Counter(axis_label(name, v) for v in vals)  # O(n), not list.count per value
            dup = sorted((x for x, k in counts.items() if k > 1), key=str)
            if dup:
                errors.append(((name,), f"duplicate values {dup!r}; list each value once"))
        for name, unit in self.units.items():
            try:
                import astropy.units as u

                u.Unit(AXIS_UNITS[name]).to(u.Unit(unit))
            except (TypeError, ValueError, u.UnitConversionError):
                errors.append((("units", name), f"{unit!r} is not a unit of {AXIS_UNITS[name]}"))
        _raise(errors, "StudyAxes")
        return self

    def display(self, name: str) -> tuple[str, float]:
        """(unit, factor) to print values of axis ``name``: printed = stored × factor."""
        base = AXIS_UNITS.get(name, "1")
        unit = self.units.get(name, base)
        if unit == base:
            return base, 1.0
        import astropy.units as u

        return unit, float(u.Unit(base).to(u.Unit(unit)))

    def display_values(self, name: str) -> list[str] | None:
        """Axis ``name``'s values as quantity strings in the unit the spec used (``"10.0 lyr"``).

        12 significant digits, as the report prints them, so a spec written back in that unit
        reads the same values again (``"10 lyr"`` → pc → ``"10.0 lyr"``)."""
        vals = getattr(self, name)
        if vals is None:
            return None
        unit, factor = self.display(name)
        return [f"{float(f'{v * factor:.12g}')!r} {unit}" for v in vals]


class MetricsSpec(_Model):
    """How the map quality of each grid point is measured (workers.study_metrics)."""

    top_n: int = Field(10, ge=1, le=100, description="number of brightest true population centres to look for [1]")
    match_radius: Q("deg", "radius within which a centre counts as recovered (default 180/lmax)", gt=0, le=180) | None = None
    peak_significance: float = Field(2.0, ge=0, le=100, description="a recovered maximum must exceed the map mean by "
                                                                    "this many posterior σ [1]")
    grid_lat: int | None = Field(None, ge=8, le=720, description="latitude cells of the metric grid (default "
                                                                 "max(36, 6 lmax)); longitude has twice as many [1]")


class OutputSpec(_Model):
    """What the study store keeps besides the metrics."""

    maps: bool = Field(False, description="also store every recovered map and its σ map (one chunk per point)")
    map_lat: int = Field(45, ge=8, le=361, description="latitude cells of the stored maps; longitude has twice as many")


class StudySpec(_Model):
    """A trade study: ``base`` campaign × ``axes``; every grid point is a campaign."""

    schema_version: Literal[1] = SCHEMA_VERSION
    name: Name = "study"
    base: CampaignSpec = Field(description="the campaign every grid point starts from")
    axes: StudyAxes = StudyAxes()
    replicates: int | None = Field(None, ge=1, le=10_000, description="noise replicates: seeds base.seed + 0..N-1 "
                                                                      "(alternative to axes.seed)")
    noise_scale: Literal["estimated", "known"] = Field(
        "estimated", description="as the campaign's inversion.noise_scale, and solved exactly as a campaign map is "
                                 "(fitted above lmax, those modes integrated out): 'estimated' lets the evidence fit "
                                 "the noise scale, 'known' takes the radiometer sigma as exact")
    metrics: MetricsSpec = MetricsSpec()
    outputs: OutputSpec = OutputSpec()

    def in_display_units(self, data: dict) -> None:
        """Write the quantity axes of a dump (``data``, :func:`mission.campaign.spec.dump_spec`) in
        the units the spec used (``axes.units``), in place."""
        for name in QUANTITY_AXES:
            shown = self.axes.display_values(name)
            if shown is not None and name in data.get("axes", {}):
                data["axes"][name] = shown

    @model_validator(mode="before")
    @classmethod
    def _grid_size_first(cls, data):
        """Refuse an over-size grid before any value is validated (issue 26: a 10,000-value axis
        cost 107 s of per-value parsing and an O(n²) duplicate check before its 413)."""
        n = raw_grid_points(data)
        if n is not None and n > MAX_POINTS:
            raise PydanticCustomError("grid_size", "axes: the grid has {n} points > {limit}; sweep fewer values or "
                                                   "split the study", {"n": n, "limit": MAX_POINTS})
        return data

    @model_validator(mode="after")
    def _consistent(self):
        errors = []
        base, axes = self.base, self.axes
        if self.replicates is not None and axes.seed is not None:
            errors.append((("replicates",), "give either 'replicates' or 'axes.seed', not both"))
        if base.noise.kind not in ("link_budget", "snr"):
            errors.append((("base", "noise", "kind"), f"a study measures map quality against noise: use 'link_budget' "
                                                      f"or 'snr', got {base.noise.kind!r}"))
        if base.inversion.method != "regularized":
            errors.append((("base", "inversion", "method"), "a study inverts with the cached normal equations of the "
                                                            f"regularized solver: set 'regularized', got {base.inversion.method!r}"))
        for name in ("telescope", "network", "eirp_per_person", "eirp_total"):
            if getattr(axes, name) is not None and base.noise.kind != "link_budget":
                errors.append((("axes", name), f"sweeping {name} needs base.noise.kind 'link_budget' (the SEFD and EIRP "
                                               f"enter only through the link budget), got {base.noise.kind!r}"))
        if errors:
            _raise(errors, "StudySpec")
        base_data = base.model_dump(mode="json")
        for name in AXES:
            for i, v in enumerate(getattr(axes, name) or ()):
                try:
                    CampaignSpec.model_validate(_apply(json.loads(json.dumps(base_data)), name, v))
                except ValidationError as exc:
                    for err in exc.errors():
                        where = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-"))
                        msg = err["msg"].removeprefix("Value error, ")
                        errors.append((("axes", name, i), f"{axis_label(name, v)!r} gives an invalid campaign: "
                                                          f"{where or '<root>'}: {msg}"))
        if self.n_points > MAX_POINTS:
            errors.append((("axes",), f"the grid has {self.n_points} points > {MAX_POINTS}; sweep fewer values or "
                                      "split the study"))
        _raise(errors, "StudySpec")
        return self

    # --- the grid -------------------------------------------------------------------------
    def seeds(self) -> list[int]:
        if self.axes.seed is not None:
            return list(self.axes.seed)
        return [self.base.seed + i for i in range(self.replicates or 1)]

    def swept(self) -> list[str]:
        """Swept axis names in grid order (``seed`` excluded: it is the replicate dimension)."""
        return [a for a in AXES if a != "seed" and getattr(self.axes, a) is not None]

    def dims(self) -> list[tuple[str, list]]:
        """(dimension name, axis values) of the grid; the last is ``("replicate", seeds)``."""
        return [(a, list(getattr(self.axes, a))) for a in self.swept()] + [("replicate", self.seeds())]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.dims())

    @property
    def n_points(self) -> int:
        return math.prod(self.shape)

    def point_spec(self, index: tuple[int, ...]) -> CampaignSpec:
        """The campaign at grid ``index`` (one integer per dimension of :meth:`dims`)."""
        dims = self.dims()
        if len(index) != len(dims) or any(not 0 <= i < len(v) for i, (_, v) in zip(index, dims)):
            raise IndexError(f"index: {index!r} is outside the grid of shape {self.shape}")
        data = self.base.model_dump(mode="json")
        for (name, values), i in zip(dims, index):
            data = _apply(data, "seed" if name == "replicate" else name, values[i])
        flat = 0
        for n, i in zip(self.shape, index):
            flat = flat * n + i
        data["name"] = f"{self.name}-{flat:06d}"[:200]
        return CampaignSpec.model_validate(data)

    def iter_points(self) -> Iterator[tuple[int, tuple[int, ...]]]:
        """(flat index, grid index) of every point, C order."""
        for flat, idx in enumerate(itertools.product(*(range(n) for n in self.shape))):
            yield flat, idx

    def labels(self, index: tuple[int, ...]) -> dict[str, Any]:
        """Axis name → printable value at ``index`` (``seed`` for the replicate)."""
        out = {}
        for (name, values), i in zip(self.dims(), index):
            out["seed" if name == "replicate" else name] = axis_label(name, values[i])
        return out

    def spec_hash(self) -> str:
        """SHA-256 of the canonical JSON of the study (identifies a study store)."""
        canon = json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()


def example_study(observer: str = "distant") -> StudySpec:
    """A small study that runs in a few minutes on a laptop (two workers).

    ``"distant"`` (SEFD only, continuous tracking): three telescopes of increasing SEFD × two
    distances × three night counts × three EIRPs × two noise replicates (108 campaigns) of the
    paper's cities seen by a distant observer (tilt 20°, so the north–south ambiguity is
    lifted), l ≤ 8. A "night" is one 24-h block of continuous observation: the telescope
    enters only through its SEFD, with no site, horizon or elevation limit. Points differing
    only in telescope, EIRP or seed share one noise-free forward product: 3 forward products.

    ``"ground"``: the same Earth twin around Ross 128 (the catalogue target at 11 ly, Dec
    +0.8°, visible from both hemispheres), observed by SKA1-Mid, FAST and GBT *at their sites*:
    each night is the window while the target is above the telescope's elevation limit, with
    the barycentric and orbital drifts of a real campaign. Three telescopes × three night
    counts × three EIRPs × two replicates (54 campaigns); the site sets the windows, so each
    telescope × nights is its own forward product (9).

    ``"network"``: the ground study's Earth twin over networks of sites instead of single
    telescopes — SKA1-Mid (21° E) alone, with GBT (80° W), and with GBT and FAST (107° E) —
    each site with its own window, SEFD and elevation limit: 3 networks × 2 night counts × 3
    EIRPs, one replicate (18 campaigns, 6 forward products), on coarser grids than the ground
    study (48 time bins per rotation, 24 channels, lmax 4) so that it runs in minutes: the
    dense noise-free solve of a ground forward product grows as its internal degree cubed.
    """
    if observer == "network":
        ground = example_study("ground").model_dump(mode="json")
        ground["base"]["observation"].update(time_step=f"{SIDEREAL_DAY_H * 3600 / 48!r} s", channels=24)
        ground["base"]["inversion"]["lmax"] = 4
        ground["axes"]["telescope"] = None
        ground["axes"].update(network=[["SKA1-Mid"], ["SKA1-Mid", "GBT"], ["SKA1-Mid", "GBT", "FAST"]], nights=[1, 2])
        ground.update(name="ground-network-trade", replicates=1)
        return StudySpec.model_validate(ground)
    if observer == "ground":
        base = CampaignSpec(
            name="ross128-earth-twin",
            target=TargetSpec(name="Ross 128 b", orbit="catalog", planet=PlanetSpec(tilt=20.0)),
            emission=EmissionSpec(model="horizon"), observer=ObserverSpec(kind="ground", telescope="SKA1-Mid"),
            observation=ObservationSpec(start="2027-03-01T00:00:00", nights=1, time_step=SIDEREAL_DAY_H * 3600 / 240,
                                        channels=96, span=1.8e-6, f0=1.42),
            noise=NoiseSpec(kind="link_budget", eirp_per_person=1e4), seed=1, inversion=InversionSpec(lmax=8))
        return StudySpec(name="ground-telescope-trade", base=base,
                         axes=StudyAxes(telescope=["SKA1-Mid", "FAST", "GBT"], nights=[1, 3, 9],
                                        eirp_per_person=["300 W", "3000 W", "30000 W"]),
                         replicates=2)
    if observer != "distant":
        raise ValueError(f"observer: must be 'distant', 'ground' or 'network', got {observer!r}")
    base = CampaignSpec(
        name="earth-twin", target=TargetSpec(orbit="none", distance=5.0, planet=PlanetSpec(tilt=20.0)),
        emission=EmissionSpec(model="horizon"),
        observer=ObserverSpec(kind="distant", telescope="SKA1-Mid"),
        observation=ObservationSpec(nights=1, time_step=SIDEREAL_DAY_H * 3600 / 240, channels=96, span=1.8e-6, f0=1.42),
        noise=NoiseSpec(kind="link_budget", eirp_per_person=1e4), seed=1, inversion=InversionSpec(lmax=8))
    return StudySpec(name="telescope-trade-sefd-only", base=base,
                     axes=StudyAxes(telescope=["SKA1-Mid", "MeerKAT", "GBT"], distance=["5 lyr", "10 lyr"],
                                    nights=[1, 3, 9], eirp_per_person=["100 W", "1000 W", "10000 W"]),
                     replicates=2)


def load_study(path) -> StudySpec:
    """Read a study spec from a YAML or JSON file; raise :class:`~mission.campaign.spec.SpecError`."""
    from mission.campaign.spec import load_spec

    return load_spec(path, model=StudySpec)
