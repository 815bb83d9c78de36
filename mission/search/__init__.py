"""``technomap search`` over FBH5/filterbank observations (issue 29): lazy reading (:mod:`.data`),
the search, its false-alarm probability and the injection–recovery EIRP limit (:mod:`.run`),
the plot (:mod:`.plot`) and the JSON/text report (:mod:`.report`). Kernels: :mod:`workers.search`."""
