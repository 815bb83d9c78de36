"""``technomap invert``: spherical-harmonic map from a spectrogram product (paper Section 3)."""
from __future__ import annotations

import click

from .output import emit, format_option
from .params import friendly_errors


def _product_kind(path) -> str | None:
    """``technomap_product`` of the zarr store at ``path`` (None when unreadable)."""
    try:
        import zarr

        return zarr.open_group(str(path), mode="r").attrs.get("technomap_product")
    except Exception:  # noqa: BLE001 - unreadable stores get the inversion's own one-line error
        return None


@click.command()
@click.argument("spectrogram", type=click.Path())
@click.option("--lmax", default=20, show_default=True, type=click.IntRange(0, 200), help="Largest degree l.")
@click.option("--method", type=click.Choice(["analytic", "regularized"]), default="regularized", show_default=True,
              help="analytic: the paper's Eqs. 13-16 (tilt 0, whole rotations); regularized: evidence-regularized "
                   "least squares for any beam, tilt and coverage.")
@click.option("--out", default="map.zarr", show_default=True, type=click.Path(), help="Map product (zarr v3).")
@click.option("--plot", "plot_path", type=click.Path(), help="Map PNG with coastlines (paper Fig. 7).")
@click.option("--spectrum-plot", type=click.Path(), help="Power-spectrum PNG |P~(mΩ, Δf)|² (paper Fig. 5).")
@click.option("--grid", default="181x360", show_default=True, help="Map grid n_lat x n_lon.")
@format_option
@friendly_errors
def invert(spectrogram, lmax, method, out, plot_path, spectrum_plot, grid, fmt):
    """Recover the transmitter map a_lm from SPECTROGRAM (a `technomap simulate` product).

    Writes alm(l, m), alm_sigma, constrained, intensity(lat, lon), intensity_sigma and
    power_spectrum(harmonic, frequency), with the method, regularization and null space in
    the attributes. Where the map cannot be trusted as labelled (nothing constrained, the
    prior's scale at its bound, ground the beam never sees) a `warning:` line says so and the
    product's ``warning`` attribute holds the same words. If the product has a truth group, the correlations with the catalogue
    truth (on the constrained modes) are printed and stored.
    """
    from mission.maps import invert_spectrogram_product

    if _product_kind(spectrogram) == "campaign":
        raise click.UsageError(f"{spectrogram} is a campaign store; invert it with "
                               f"`technomap campaign invert {spectrogram}`")
    try:
        n_lat, n_lon = (int(x) for x in grid.lower().split("x"))
    except ValueError:
        raise click.BadParameter("must look like 181x360", param_hint="--grid") from None
    lines = invert_spectrogram_product(spectrogram, lmax=lmax, method=method, out=out, plot=plot_path,
                                       spectrum_plot=spectrum_plot, n_lat=n_lat, n_lon=n_lon)
    emit(fmt, {"spectrogram": spectrogram, "out": out, "method": method, "lmax": lmax,
               "plots": [p for p in (plot_path, spectrum_plot) if p], "report": lines,
               "warnings": [x[len("warning: "):] for x in lines if x.startswith("warning: ")]}, lines)
