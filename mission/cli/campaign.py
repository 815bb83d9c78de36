"""``technomap campaign``: example, validate, plan, run, status and invert multi-night campaigns."""
from __future__ import annotations

import click

from .params import friendly_errors, load_or_exit, progress_callback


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
    if spec_path in ("ground", "moon", "distant"):
        return example_spec(spec_path)
    return load_or_exit(load_spec, spec_path)


@campaign.command()
@click.option("--observer", type=click.Choice(["ground", "moon", "distant"]), default="distant", show_default=True)
@click.option("--format", "fmt", type=click.Choice(["yaml", "json"]), default="yaml", show_default=True)
def example(observer, fmt):
    """Print a small valid campaign spec of each observer kind."""
    from mission.campaign.spec import dump_spec, example_spec

    click.echo(dump_spec(example_spec(observer), fmt))


@campaign.command()
@click.argument("spec", type=click.Path(dir_okay=False))
def validate(spec):
    """Check SPEC (YAML or JSON); print every error with its field path."""
    s = _load(spec)
    click.echo(f"{spec}: valid campaign {s.name!r} (schema_version {s.schema_version}, hash {s.spec_hash()[:12]})")


@campaign.command()
@click.argument("spec", required=False)
@click.option("--plot", "plot_path", type=click.Path(), help="Draw the rotational-phase coverage (PNG).")
@friendly_errors
def plan(spec, plot_path):
    """Print the blocks of SPEC (a file, or ground|moon|distant for an example)."""
    from mission.campaign.planner import describe, plan_campaign

    p = plan_campaign(_load(spec))
    for line in describe(p):
        click.echo(line)
    if plot_path:
        from mission.campaign.plots import plot_coverage

        plot_coverage(p, plot_path)
        click.echo(f"wrote {plot_path}")


@campaign.command()
@click.argument("spec", required=False)
@click.option("--out", default="campaign.zarr", show_default=True, type=click.Path(), help="Campaign zarr store (path or fsspec URL).")
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", help="tcp://HOST:8786 (default: embedded LocalCluster).")
@click.option("--workers", "n_workers", default=2, show_default=True, type=click.IntRange(1, 64), help="LocalCluster workers.")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write PNGs beside the store.")
@friendly_errors
def run(spec, out, scheduler, n_workers, plots):
    """Run SPEC (default: the distant example) end to end: blocks, stack, map, plots.

    Re-running on an existing store resumes: done blocks are skipped, never recomputed.
    """
    from mission.campaign.pipeline import run_campaign
    from mission.campaign.planner import plan_campaign
    from mission.cluster import dask_client

    s = _load(spec)
    p = plan_campaign(s)  # every check happens before anything is submitted
    click.echo(f"campaign {s.name!r}: {p.n_blocks} blocks x {p.n_time} x {p.n_chan} -> {out}")
    with dask_client(scheduler, n_workers) as client:
        click.echo(f"dask dashboard: {client.dashboard_link}")
        with progress_callback(p.n_blocks, "blocks") as progress:
            result = run_campaign(p, out, client, plots=plots, on_progress=progress)
        res = result.blocks
        if res.damaged:
            click.echo(f"blocks: {len(res.damaged)} damaged done block(s) failed verification and were "
                       f"recomputed: {block_ranges(res.damaged)}", err=True)
        click.echo(f"blocks: {len(res.computed)} computed, {len(res.skipped)} already done ({res.seconds:.1f} s)")
        for line in result.lines:
            click.echo(line)


@campaign.command()
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@friendly_errors
def status(store):
    """Blocks done (and verified) / total of a campaign STORE, and any damaged blocks."""
    from mission.campaign.store import store_report

    done, total, damaged = store_report(store)
    extra = f"; {len(damaged)} damaged: {block_ranges(damaged)} (re-run to recompute)" if damaged else ""
    click.echo(f"{store}: {done}/{total} blocks done{extra}")


@campaign.command()
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@friendly_errors
def verify(store):
    """Check every done block of STORE against its checksum and content digest.

    Exit status 0 when every done block verifies, 1 when any is damaged (one line per block).
    """
    from mission.campaign.store import store_report

    done, total, damaged = store_report(store)
    for block, reason in sorted(damaged.items()):
        click.echo(f"{store}: block {block}: {reason}", err=True)
    if damaged:
        raise click.ClickException(f"{store}: {len(damaged)} damaged block(s): {block_ranges(damaged)}; "
                                   "re-run the campaign to recompute them")
    click.echo(f"{store}: {done}/{total} blocks done, all verified")


@campaign.command("invert")
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--plots/--no-plots", default=True, show_default=True)
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", help="tcp://HOST:8786 (default: embedded LocalCluster).")
@friendly_errors
def invert_cmd(store, plots, scheduler):
    """Invert the stacked products of STORE into its ``map`` group."""
    from mission.campaign.pipeline import finish_products
    from mission.campaign.store import plan_from_store
    from mission.cluster import dask_client

    with dask_client(scheduler) as client:
        for line in finish_products(plan_from_store(store), store, plots=plots, client=client):
            click.echo(line)
