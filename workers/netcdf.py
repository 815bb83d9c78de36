"""netCDF4 copies of products (the service's downloads, ``Dataset.to_netcdf`` users): a pure coder
and one atomic writer.

netCDF4 (HDF5) is written through h5netcdf, so no netCDF-C library is needed. netCDF has no
complex type that every reader accepts (h5netcdf 1.8 stores numpy complex as an HDF5
compound type, which older netCDF-C/netCDF4-python readers and most non-Python tools do not
decode as complex; netCDF3 refuses complex128 outright), so each complex variable ``x`` becomes two
float variables ``x_real`` and ``x_imag`` with the same dimensions and units, and
``x_real`` carries ``complex_pair = "x_real x_imag"``; :func:`decode_complex` reverses it.
Attributes become plain netCDF types (bool → int, dict/list → JSON text, None dropped).

The file is CF-1.10 as IOOS compliance-checker judges it (``tests/test_cf_compliance.py``):

* ``units`` are what UDUNITS parses (:func:`workers.units.udunits`): power counted in people
  is dimensionless (``population sr-1`` → ``sr-1``); the technomap unit is kept in
  ``technomap_units`` and a ``comment`` says what the count is;
* coordinate variables (1-D, named after their dimension) carry no ``_FillValue`` (CF 2.5.1);
  data variables keep xarray's NaN ``_FillValue``;
* a coordinate variable is numeric (CF 1.3, strictly monotonic): a string index such as a
  trade study's ``telescope`` becomes the label variable ``telescope_label`` (CF 6.1), with
  ``technomap_coordinate = "telescope"`` so that :func:`decode_complex` makes it the index again.

Invariant: ``decode_complex(netcdf_dataset(ds))`` has the values and ``units`` of ``ds``.
"""
from __future__ import annotations

import json
import os
import uuid

import numpy as np


def _plain_attrs(a: dict) -> dict:
    out = {}
    for k, v in a.items():
        if v is None:
            continue
        if isinstance(v, (bool, np.bool_)):
            v = int(v)
        elif isinstance(v, (dict, list, tuple)) and not (isinstance(v, (list, tuple)) and v and
                                                          all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                              for x in v)):
            v = json.dumps(v)
        out[k] = v
    return out


#: the ``comment`` a variable gets when its power unit (people) becomes dimensionless
POPULATION_COMMENT = ("source power counted in people (one person = one unit of source power, paper Sec. 2), "
                      "a dimensionless count; technomap_units names it")


def _udunits_attrs(attrs: dict) -> dict:
    """``attrs`` with ``units`` as UDUNITS parses it, the technomap unit kept beside it."""
    from .units import udunits

    if "units" not in attrs:
        return attrs
    text = str(attrs["units"])
    cf = udunits(text)
    if cf == text:
        return attrs
    out = {**attrs, "units": cf, "technomap_units": text}
    if "population" in text:
        out["comment"] = f"{attrs['comment']}; {POPULATION_COMMENT}" if attrs.get("comment") else POPULATION_COMMENT
    return out


def netcdf_dataset(ds, provenance: dict | None = None):
    """A copy of ``ds`` that every netCDF4 reader accepts (complex split, plain attrs).

    ``provenance`` (e.g. the store's software version, spec and seed) is merged into the
    global attributes without overriding the dataset's own.
    """
    ds = ds.copy()
    for name in list(ds.variables):
        var = ds[name]
        if np.iscomplexobj(var.values):
            if name in ds.coords:
                ds = ds.drop_vars(name)
                continue
            long_name = var.attrs.get("long_name", name)
            ds[f"{name}_real"] = var.real.assign_attrs({**var.attrs, "long_name": f"real part of {long_name}",
                                                         "complex_pair": f"{name}_real {name}_imag"})
            ds[f"{name}_imag"] = var.imag.assign_attrs({**var.attrs, "long_name": f"imaginary part of {long_name}"})
            ds = ds.drop_vars(name)
    for dim in [d for d in ds.dims if d in ds.coords and ds[d].dtype.kind in "OSUT"]:
        ds = ds.reset_index(dim).rename_vars({dim: f"{dim}_label"})
        ds[f"{dim}_label"].attrs["technomap_coordinate"] = dim
    for name in ds.variables:
        ds[name].attrs = _plain_attrs(_udunits_attrs(ds[name].attrs))
        # a coordinate variable has no _FillValue (CF 2.5.1); xarray adds NaN to floats unless told
        ds[name].encoding = {"_FillValue": None} if name in ds.dims else {}
    ds.attrs = _plain_attrs({**(provenance or {}), **ds.attrs})
    return ds


def decode_complex(ds):
    """Rebuild the complex variables and the technomap ``units`` of a dataset written by
    :func:`netcdf_dataset`."""
    ds = ds.copy()
    for name in ds.variables:
        a = dict(ds[name].attrs)
        if "technomap_units" in a:
            a["units"] = a.pop("technomap_units")
            comment = str(a.pop("comment", "")).removesuffix(POPULATION_COMMENT).removesuffix("; ")
            ds[name].attrs = {**a, "comment": comment} if comment else a
    for name in [n for n in ds.coords if "technomap_coordinate" in ds[n].attrs]:
        dim = ds[name].attrs["technomap_coordinate"]
        ds = ds.rename_vars({name: dim}).set_xindex(dim)
        ds[dim].attrs = {k: v for k, v in ds[dim].attrs.items() if k != "technomap_coordinate"}
    for name in list(ds.data_vars):
        if name not in ds:  # the imaginary half of a pair already rebuilt
            continue
        pair = str(ds[name].attrs.get("complex_pair", "")).split()
        if len(pair) == 2 and pair[1] in ds:
            base = name[: -len("_real")]
            attrs = {k: v for k, v in ds[name].attrs.items() if k != "complex_pair"}
            attrs["long_name"] = str(attrs.get("long_name", base)).removeprefix("real part of ")
            ds[base] = (ds[pair[0]] + 1j * ds[pair[1]]).assign_attrs(attrs)
            ds = ds.drop_vars(pair)
    return ds


def write_netcdf4(ds, dest, provenance: dict | None = None) -> str:
    """Write ``netcdf_dataset(ds, provenance)`` as netCDF4 (h5netcdf) at ``dest``, atomically."""
    dest = os.fspath(dest)
    tmp = os.path.join(os.path.dirname(os.path.abspath(dest)), f".{os.path.basename(dest)}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        netcdf_dataset(ds, provenance).to_netcdf(tmp, engine="h5netcdf", format="NETCDF4")
        os.replace(tmp, dest)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return dest
