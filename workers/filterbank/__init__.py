"""SETI filterbank interchange: FBH5 (HDF5) and sigproc ``.fil``, with no blimpy dependency.

Two layers, kept apart (style guide §4):

* **Pure coders** — :func:`export_baseline` (the export baseline, :mod:`.conversion`), :func:`make_header`, :func:`check_header` (:mod:`.header`: the shared
  field model, telescope ids and validation), :func:`encode_sigproc_header` /
  :func:`decode_sigproc_header` (:mod:`.sigproc`), :func:`to_file_order` /
  :func:`spectrogram_from_file` and the turboSETI file splitting (:mod:`.conversion`). They
  turn a spectrogram's grids into header fields and back, and bytes into dicts and back,
  without touching storage. Invariant: ``decode_sigproc_header(encode_sigproc_header(h))``
  returns ``h`` (angles to the 1e-9 s packing precision), and ``spectrogram_from_file``
  undoes ``to_file_order`` exactly, in either frequency order.
* **File I/O** — :func:`write_fbh5`, :func:`read_fbh5` (:mod:`.fbh5`), :func:`write_fil`,
  :func:`read_fil` (:mod:`.fil`) (h5py and struct only). Writes are atomic
  (:mod:`.atomic`): a temporary file beside the target is renamed into place, so a failure
  never leaves a half-written file. Reads check the header and the data size *before*
  returning anything: a truncated file is refused, not half-read.

The formats (what blimpy, turboSETI and setigen read) are described where they are coded:
the header fields in :mod:`.header`, the FBH5 layout in :mod:`.fbh5`, the sigproc keyword
coding in :mod:`.sigproc`, and why exported files are short and hold a power-of-two number
of spectra in :mod:`.conversion`.

References
----------
.. [1] D. Lorimer, *SIGPROC* user guide, header keywords (sigproc.sourceforge.net).
.. [2] UCBerkeleySETI/blimpy: ``blimpy/io/sigproc.py`` (keyword types),
       ``blimpy/io/hdf_writer.py`` and ``hdf_reader.py`` (FBH5 layout),
       ``blimpy/ephemeris/observatory_info.csv`` (telescope ids).
.. [3] Lebofsky et al. 2019, PASP 131, 124505, "The Breakthrough Listen search for
       intelligent life: public data, formats, reduction and archiving".
"""
from .conversion import (BASELINES, ObservedModel, export_baseline, power_of_two_floor, spectrogram_from_file,
                         split_bounds, to_file_order)
from .fbh5 import read_fbh5, write_fbh5
from .fil import read_fil, write_fil
from .header import (MJD_UNIX_EPOCH, REQUIRED_FIELDS, TELESCOPE_IDS, WRITTEN_FIELDS,
                     check_header, make_header, telescope_id, telescope_name)
from .sigproc import (SIGPROC_KEYWORDS, decode_sigproc_header, encode_sigproc_header,
                      pack_sigproc_angle, unpack_sigproc_angle)

__all__ = [
    "BASELINES", "MJD_UNIX_EPOCH", "REQUIRED_FIELDS", "SIGPROC_KEYWORDS", "TELESCOPE_IDS", "WRITTEN_FIELDS",
    "ObservedModel", "check_header", "decode_sigproc_header", "encode_sigproc_header", "export_baseline",
    "make_header", "pack_sigproc_angle", "power_of_two_floor", "read_fbh5", "read_fil",
    "spectrogram_from_file", "split_bounds", "telescope_id", "telescope_name", "to_file_order",
    "unpack_sigproc_angle", "write_fbh5", "write_fil",
]
