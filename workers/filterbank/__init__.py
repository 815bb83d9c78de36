"""SETI filterbank interchange: FBH5 (HDF5) and sigproc ``.fil`` (see :mod:`.header`)."""
from .header import (MJD_UNIX_EPOCH, REQUIRED_FIELDS, SIGPROC_KEYWORDS, TELESCOPE_IDS,
                     WRITTEN_FIELDS, ObservedModel, check_header, decode_sigproc_header,
                     encode_sigproc_header, make_header, pack_sigproc_angle, power_of_two_floor,
                     read_fbh5, read_fil, spectrogram_from_file, split_bounds, telescope_id,
                     telescope_name, to_file_order, unpack_sigproc_angle, write_fbh5, write_fil)

__all__ = [
    "MJD_UNIX_EPOCH", "REQUIRED_FIELDS", "SIGPROC_KEYWORDS", "TELESCOPE_IDS", "WRITTEN_FIELDS",
    "ObservedModel", "check_header", "decode_sigproc_header", "encode_sigproc_header",
    "make_header", "pack_sigproc_angle", "power_of_two_floor", "read_fbh5", "read_fil",
    "spectrogram_from_file", "split_bounds", "telescope_id", "telescope_name", "to_file_order",
    "unpack_sigproc_angle", "write_fbh5", "write_fil",
]
