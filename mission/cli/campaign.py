"""``technomap campaign``: example, validate, plan, run, status and invert multi-night campaigns."""
from __future__ import annotations

import click

from .output import emit, format_option, note
from .params import friendly_errors, load_or_exit
from .progress import Progress

#: phases of `campaign run`, in order (the last one only with --plots)
RUN_PHASES = ("plan", "cluster", "blocks", "stack", "map", "plots")


class StoreParam(click.ParamType):
    """A store given as a local directory or an fsspec URL (``s3://bucket/p/x.zarr``) that exists."""

    name = "store"

    def convert(self, value, param, ctx):
        from workers import storage

        value = str(value)
        if not storage.is_remote(value):
            return click.Path(exists=True, file_okay=False).convert(storage.normalize(value), param, ctx)
        try:
            found = storage.check_readable(value)  # read-only: no probe object is written
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
        if not found:
            self.fail(f"{value}: no store there (no zarr.json under that prefix; if a run was writing it, "
                      f"`technomap campaign run SPEC --out {value}` starts it over)", param, ctx)
        return value


STORE = StoreParam()


def incomplete_note(store) -> None:
    """One line on stderr when STORE has no commit marker (its run has not finished)."""
    from workers.storage import incomplete_note as note_for

    line = note_for(store)
    if line:
        click.echo(line, err=True)


@click.group()
def campaign():
    """Multi-night observing campaigns run as Dask tasks into a zarr store."""


def block_ranges(blocks) -> str:
    from workers.campaign_store import block_ranges as ranges  # numpy only when needed

    return ranges(blocks)


def _load(spec_path):
    from mission.campaign.spec import example_spec, load_spec

    if spec_path is None:
        return example_spec("distant")
    if spec_path in ("ground", "network", "moon", "distant", "moon_reflection"):
        return example_spec(spec_path)
    return load_or_exit(load_spec, spec_path)


@campaign.command()
@click.option("--observer", type=click.Choice(["ground", "network", "moon", "distant", "moon_reflection"]),
              default="distant",
              show_default=True,
              help="ground: a telescope on Earth, nights; network: the ground example on three sites (SKA1-Mid, "
                   "Parkes, IAR 30m); moon: Earth seen from the Moon; distant: an Earth twin far away; "
                   "moon_reflection: Earth's leakage bounced off the Moon into FAST at 1.42 GHz.")
@click.option("--format", "fmt", type=click.Choice(["yaml", "json"]), default="yaml", show_default=True,
              help="Spec syntax to print (both load with `campaign validate`).")
def example(observer, fmt):
    """Print a small valid campaign spec of each observer kind."""
    from mission.campaign.spec import dump_spec, example_spec

    click.echo(dump_spec(example_spec(observer), fmt))


@campaign.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@format_option
def validate(spec, fmt):
    """Check SPEC (YAML or JSON); print every error with its field path."""
    s = _load(spec)
    emit(fmt, {"spec": spec, "valid": True, "name": s.name, "schema_version": s.schema_version,
               "spec_hash": s.spec_hash()},
         [f"{spec}: valid campaign {s.name!r} (schema_version {s.schema_version}, hash {s.spec_hash()[:12]})"])


def _plan_doc(p) -> dict:
    """The plan as JSON: what ``describe`` prints, with field names and units."""
    import numpy as np

    from mission.campaign.network import longitude_coverage, site_records
    from workers.orbit import C_M_S

    blocks = []
    for b in p.blocks:
        ph = np.degrees(b.fold_phase % (2 * np.pi))
        blocks.append({"index": b.index, "start_mjd": b.start_mjd, "duration_h": b.n_time * p.time_step / 3600,
                       "phase_start_deg": float(ph[0]), "phase_end_deg": float(ph[-1]),
                       "v_total_min_kms": float(b.beta.min()) * C_M_S / 1e3,
                       "v_total_max_kms": float(b.beta.max()) * C_M_S / 1e3, "noise_sigma": b.noise_sigma,
                       **({"site": p.sites[b.site].name} if p.sites else {})})
    cov = p.coverage()
    return {"name": p.spec.name, "observer": p.spec.observer.kind, "spec_hash": p.spec_hash,
            "target": p.target_name, "n_blocks": p.n_blocks, "n_time": p.n_time, "time_step_s": p.time_step,
            "n_chan": p.n_chan, "n_rest_chan": p.rest.n, "doppler_span": p.planet.doppler_span,
            "phase_coverage": float(np.count_nonzero(cov) / cov.size), "blocks": blocks,
            **({"cadence": p.cadence.summary()} if p.cadence is not None else {}),
            **({"sites": site_records(p.sites)} if p.sites else {}),
            "longitude_coverage": longitude_coverage(p).doc()}


@campaign.command()
@click.argument("spec", required=False)
@click.option("--plot", "plot_path", type=click.Path(), help="Draw the rotational-phase coverage (PNG).")
@format_option
@friendly_errors
def plan(spec, plot_path, fmt):
    """Print the blocks of SPEC (a file, or ground|network|moon|distant for an example) and the planet
    longitudes each site covers, with their co-added SNR."""
    from mission.campaign.planner import describe, plan_campaign

    p = plan_campaign(_load(spec))
    doc, lines = _plan_doc(p), describe(p)
    if plot_path:
        from mission.campaign.plots import plot_coverage

        plot_coverage(p, plot_path)
        doc["plot"] = plot_path
        lines.append(f"wrote {plot_path}")
    emit(fmt, doc, lines)


@campaign.command()
@click.argument("spec", required=False)
@click.option("--out", default="campaign.zarr", show_default=True, type=click.Path(),
              help="Campaign zarr store: a path, file:// or s3://bucket/prefix/x.zarr (endpoint and credentials "
                   "from TECHNOMAP_S3_* / AWS_* in the environment).")
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", help="tcp://HOST:8786 (default: embedded LocalCluster).")
@click.option("--workers", "n_workers", default=2, show_default=True, type=click.IntRange(1, 64), help="LocalCluster workers.")
@click.option("--plots/--no-plots", default=True, show_default=True,
              help="Write PNGs beside the store (x.zarr -> x_map.png ..., objects for an s3:// store).")
@format_option
@friendly_errors
def run(spec, out, scheduler, n_workers, plots, fmt):
    """Run SPEC (default: the distant example) end to end: blocks, stack, map, plots.

    Re-running on an existing store resumes: done blocks are skipped, never recomputed.
    """
    from mission.campaign.pipeline import run_campaign
    from mission.campaign.planner import plan_campaign
    from mission.cluster import dask_client

    with Progress(RUN_PHASES if plots else RUN_PHASES[:-1]) as progress:
        progress.phase("plan")
        s = _load(spec)
        p = plan_campaign(s)  # every check happens before anything is submitted
        from workers.storage import check_storage

        check_storage(out)  # the store location too, before a cluster is started or a key written
        note(fmt, f"campaign {s.name!r}: {p.n_blocks} blocks x {p.n_time} x {p.n_chan} -> {out}")
        progress.phase("cluster")
        with dask_client(scheduler, n_workers) as client:
            note(fmt, f"dask dashboard: {client.dashboard_link}")
            result = run_campaign(p, out, client, plots=plots, on_phase=progress.phase,
                                  on_progress=lambda done, total: progress.advance(done, total, "blocks"))
            dashboard = client.dashboard_link
    res = result.blocks
    if res.damaged:
        click.echo(f"blocks: {len(res.damaged)} damaged done block(s) failed verification and were "
                   f"recomputed: {block_ranges(res.damaged)}", err=True)
    emit(fmt, {"store": out, "name": s.name, "spec_hash": p.spec_hash, "dask_dashboard": dashboard,
               "blocks": {"total": p.n_blocks, "computed": len(res.computed), "skipped": len(res.skipped),
                          "seconds": res.seconds},
               "damaged_recomputed": sorted(res.damaged),
               "phase_seconds": progress.durations, "report": result.lines},
         [f"blocks: {len(res.computed)} computed, {len(res.skipped)} already done ({res.seconds:.1f} s)",
          *result.lines])


@campaign.command()
@click.argument("store", type=STORE)
@format_option
@friendly_errors
def status(store, fmt):
    """Blocks done (and verified) / total of a campaign STORE, and any damaged blocks."""
    from mission.campaign.store import store_report

    done, total, damaged = store_report(store)
    incomplete_note(store)
    extra = f"; {len(damaged)} damaged: {block_ranges(damaged)} (re-run to recompute)" if damaged else ""
    emit(fmt, {"store": store, "done_blocks": done, "total_blocks": total,
               "damaged_blocks": {str(k): v for k, v in sorted(damaged.items())}},
         [f"{store}: {done}/{total} blocks done{extra}"])


@campaign.command()
@click.argument("store", type=STORE)
@format_option
@friendly_errors
def verify(store, fmt):
    """Check every done block of STORE against its checksum and content digest, and every
    product group (stack, stack_uncorrected, map) against its chunk checksums and array digests.

    Exit status 0 when everything verifies, 1 when a block or a group is damaged (one line each).
    """
    from mission.campaign.store import store_report
    from workers.campaign_store import PRODUCT_GROUPS, group_has_digests, has_group, verify_groups

    done, total, damaged = store_report(store)
    groups = verify_groups(store)
    incomplete_note(store)
    for block, reason in sorted(damaged.items()):
        click.echo(f"{store}: block {block}: {reason}", err=True)
    for group, reason in groups.items():
        click.echo(f"{store}: group {group}: {reason}", err=True)
    if damaged or groups:
        what = ([f"{len(damaged)} damaged block(s): {block_ranges(damaged)}"] if damaged else []) + \
               ([f"damaged group(s): {', '.join(groups)}"] if groups else [])
        raise click.ClickException(f"{store}: {'; '.join(what)}; re-run the campaign to recompute them")
    present = [g for g in PRODUCT_GROUPS if has_group(store, g)]
    digested = [g for g in present if group_has_digests(store, g)]
    old = [g for g in present if g not in digested]
    line = f"{store}: {done}/{total} blocks done, all verified"
    if digested:
        line += f"; groups {', '.join(digested)} verified"
    if old:  # loud: a group from before the digests is only known to decode
        line += f"; groups {', '.join(old)} decode but record no digests (written before them): content not checked"
    emit(fmt, {"store": store, "done_blocks": done, "total_blocks": total, "damaged_blocks": {}, "damaged_groups": {},
               "unchecked_groups": old}, [line])


@campaign.command("invert")
@click.argument("store", type=STORE)
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the map PNG beside the store.")
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", help="tcp://HOST:8786 (default: embedded LocalCluster).")
@format_option
@friendly_errors
def invert_cmd(store, plots, scheduler, fmt):
    """Invert the stacked products of STORE into its ``map`` group."""
    from mission.campaign.pipeline import finish_products
    from mission.campaign.store import plan_from_store
    from mission.cluster import dask_client

    with dask_client(scheduler) as client:
        lines = finish_products(plan_from_store(store), store, plots=plots, client=client)
    emit(fmt, {"store": store, "report": lines}, lines)
