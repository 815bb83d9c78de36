"""One-shot simulation: catalogue + model + planet + grids → spectrogram product (pure)."""
from __future__ import annotations

import numpy as np

from .products import spectrogram_dataset, truth_dataset
from .spectrogram import synthesize_catalog


def simulate_product(tx, model, planet, times, freqs, *, noise=None, extra=None):
    """Synthesize a spectrogram of ``tx`` and encode it (paper Eq. 5 on the given grids).

    Parameters
    ----------
    tx : Transmitters
    model, planet, times, freqs
        See :func:`workers.spectrogram.synthesize`.
    noise : callable, optional
        ``noise(signal) -> (observed, info_dict)``; when given, ``power`` holds the noisy
        spectrogram, ``signal`` the noise-free one and ``info_dict`` goes to ``noise_*`` attrs.
    extra : dict, optional
        Additional attrs (seed, f0, observer...).

    Returns
    -------
    (xarray.Dataset, xarray.Dataset)
        The spectrogram product and its ``truth`` group.
    """
    signal = synthesize_catalog(tx, model, planet, times, freqs)
    observed, info, sig = signal, None, None
    if noise is not None:
        observed, info = noise(signal)
        sig = signal
    ds = spectrogram_dataset(np.asarray(observed), times, freqs, planet=planet, model=model,
                             power_unit=tx.power_unit, signal=sig, noise=info,
                             catalog=tx.provenance, extra=extra)
    return ds, truth_dataset(tx)
