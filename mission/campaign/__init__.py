"""Campaign: spec, planner, ephemeris, runner, stacking, mapping and products.

The pipeline, in order (:mod:`.pipeline` calls these one after another):

1. :mod:`.spec` — validated :class:`~.spec.CampaignSpec`;
2. :mod:`.planner` (with :mod:`.ephemeris`) — nights, windows, per-sample geometry and β;
3. :mod:`.store` — the zarr template, or the resume check of an existing store;
4. :mod:`.blocks` — one Dask task per missing block;
5. :mod:`.stacking` — Doppler correction, phase fold, fixed-order tree reduction;
6. :mod:`.mapping` — inversion into the ``map`` group;
7. :mod:`.plots` — PNGs beside the store.

May import :mod:`mission.catalogs`, :mod:`mission.maps` and :mod:`workers`; never the
service, the CLI, studies or the paper.
"""
