"""A trade study's store is verifiable (issue 26, "every group of every store is verifiable").

Damage is done from outside, as a disk or a careless copy would: the chunk file is found
through zarr's own store listing and its bytes are changed with plain file I/O. Before this
change a flipped byte in ``full_map_correlation_mean`` turned GBT's 0.615 into 0.990 and
``study answer`` reported "yes GBT: ≈ 3.228 blocks" from it, exit 0.

The truth each test checks against is outside the code under test: the bytes on disk, the
store's own array listing (every ``zarr.json`` of node type array), and the values of the
undamaged run (points are deterministic for a given seed), not digests recomputed by us.
"""
from __future__ import annotations

import asyncio
import json
import os
import shutil

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from mission.cli import main
from mission.study import run_study
from test_study import small_study


def tiny(**update):
    """1 telescope × 1 night count × 1 replicate of test_study's small study, with maps."""
    return small_study(**{"axes": {"telescope": ["GBT"], "nights": [1]}, "replicates": 1,
                          "outputs": {"maps": True, "map_lat": 8}, **update})


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    with Client(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as c:
        yield c


@pytest.fixture(scope="module")
def reference(client, tmp_path_factory):
    store = str(tmp_path_factory.mktemp("study_integrity") / "tiny.zarr")
    run_study(tiny(), store, client)
    return store


def copy(reference, tmp_path) -> str:
    out = str(tmp_path / "tiny.zarr")
    shutil.copytree(reference, out)
    return out


def chunk_files(store: str, array: str) -> list[str]:
    """Paths of ``array``'s chunk files, from zarr's listing of the store (not our code)."""
    async def listing():
        return [k async for k in zarr.storage.LocalStore(store, read_only=True).list_prefix(f"{array}/c")]

    keys = asyncio.run(listing())
    assert keys, f"no chunk of {array} in {store}"
    return [os.path.join(store, k) for k in sorted(keys)]


def flip_byte(path: str) -> None:
    data = bytearray(open(path, "rb").read())
    data[len(data) // 2] ^= 0x5A
    with open(path, "wb") as f:
        f.write(data)


def transplant(src_store: str, src: str, store: str, dst: str) -> None:
    """Copy ``src``'s chunk file and recorded digest over ``dst``'s (file I/O on the store's
    files), then check that verify names ``dst`` as differing and answer refuses in one line."""
    a, b = chunk_files(src_store, src)[0], chunk_files(store, dst)[0]
    assert open(a, "rb").read() != open(b, "rb").read()
    shutil.copyfile(a, b)
    meta_path = os.path.join(store, "zarr.json")
    meta = json.load(open(meta_path))
    meta["attributes"]["content_digests"][dst] = json.load(open(os.path.join(src_store, "zarr.json")))[
        "attributes"]["content_digests"][src]
    json.dump(meta, open(meta_path, "w"))
    res = cli("verify", store)
    assert res.exit_code == 1 and f"array {dst}:" in res.output and "differs" in res.output, res.output
    one_line_refusal(cli("answer", store), dst)


def cli(*args):
    return CliRunner().invoke(main, ["study", *args])


def one_line_refusal(res, name: str) -> None:
    out = res.output.strip()
    assert res.exit_code == 1, res.output
    assert "Traceback" not in out and len(out.splitlines()) == 1, out
    assert name in out, out


def test_an_undamaged_store_verifies_and_every_array_has_a_digest(reference):
    res = cli("verify", reference)
    assert res.exit_code == 0 and res.output.strip().endswith("all verified"), res.output
    # the store's own listing of arrays (every zarr.json of an array node) against the recorded digests
    arrays, forward = set(), {}
    for folder, _, files in os.walk(reference):
        if "zarr.json" in files and json.load(open(os.path.join(folder, "zarr.json")))["node_type"] == "array":
            rel = os.path.relpath(folder, reference).split(os.sep)
            if rel[0] == "forward":
                forward.setdefault(rel[1], set()).add(rel[2])
            else:
                arrays.add(rel[0])
    root = json.load(open(os.path.join(reference, "zarr.json")))["attributes"]
    assert set(root["content_digests"]) == arrays and {"intensity", "snr_peak", "done", "telescope"} <= arrays
    assert forward
    for key, names in forward.items():
        attrs = json.load(open(os.path.join(reference, "forward", key, "zarr.json")))["attributes"]
        assert set(attrs["content_digests"]) == names
    # every numeric array's chunks carry the CRC32C checksum, as the campaign store's
    meta = json.load(open(os.path.join(reference, "snr_peak", "zarr.json")))
    assert "crc32c" in [c["name"] for c in meta["codecs"]]


@pytest.mark.parametrize("array", ["full_map_correlation_mean", "snr_peak", "intensity"])
def test_a_flipped_byte_is_named_by_verify_and_refused_by_answer_and_report(reference, tmp_path, array):
    store = copy(reference, tmp_path)
    flip_byte(chunk_files(store, array)[0])
    res = cli("verify", store)
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if f"array {array}:" in ln]
    assert len(lines) == 1 and "unreadable chunk" in lines[0], res.output
    one_line_refusal(cli("answer", store), array)
    one_line_refusal(cli("report", store, "--no-plots"), array)


def test_a_chunk_and_digest_copied_from_another_array_are_refused(reference, tmp_path):
    """``map_snr_mean``'s chunk and recorded digest copied over ``snr_peak_mean``'s (same shape
    and dtype): the chunk decodes cleanly, but the digest binds the array's name."""
    store = copy(reference, tmp_path)
    transplant(store, "map_snr_mean", store, "snr_peak_mean")
    assert "array map_snr_mean:" not in cli("verify", store).output


def test_a_store_without_digests_is_not_called_verified(reference, tmp_path):
    store = copy(reference, tmp_path)
    meta_path = os.path.join(store, "zarr.json")
    meta = json.load(open(meta_path))
    for key in ("content_digests", "digest_binding"):
        meta["attributes"].pop(key)
    meta.pop("consolidated_metadata", None)
    json.dump(meta, open(meta_path, "w"))
    res = cli("verify", store)
    assert res.exit_code == 0 and "content not checked" in res.output and "all verified" not in res.output, res.output


def test_resume_recomputes_damaged_points_and_forward_products(reference, client, tmp_path):
    """A flipped byte in a per-point metric and in a forward product's normal matrix: the
    resume names both, recomputes them, and the store then verifies and holds the undamaged
    run's values."""
    store = copy(reference, tmp_path)
    flip_byte(chunk_files(store, "snr_peak")[0])
    key = sorted(set(os.listdir(os.path.join(store, "forward"))) - {"zarr.json"})[0]
    flip_byte(chunk_files(store, f"forward/{key}/H")[0])
    res = run_study(tiny(), store, client)
    assert "snr_peak" in res.repaired and f"forward/{key}/H" in res.repaired, res.repaired
    assert len(res.computed) == 1 and res.forward_computed == 1
    assert cli("verify", store).output.strip().endswith("all verified")
    a = zarr.open_group(reference, mode="r", zarr_format=3, use_consolidated=False)
    b = zarr.open_group(store, mode="r", zarr_format=3, use_consolidated=False)
    for name in ("snr_peak", "full_map_correlation", "intensity", "done"):
        np.testing.assert_array_equal(b[name][...], a[name][...])
    np.testing.assert_array_equal(b[f"forward/{key}/H"][...], a[f"forward/{key}/H"][...])


def test_an_array_and_digest_copied_from_another_study_are_refused(reference, client, tmp_path):
    """Study B (SKA1-Mid in place of GBT: same shapes, other values, another study hash): its
    ``snr_peak`` chunk and recorded digest copied into A decode cleanly, but A's digests bind
    A's study hash."""
    other = str(tmp_path / "other.zarr")
    run_study(tiny(name="other", axes={"telescope": ["SKA1-Mid"], "nights": [1]}), other, client)
    transplant(other, "snr_peak", copy(reference, tmp_path), "snr_peak")


@pytest.mark.slow  # ~25 s: a moto server and a study written to it object by object
def test_on_object_storage_a_flipped_byte_is_named_and_refused(s3_server, client):
    """The same store on S3 (a moto server process): the digests are recorded there too, and a
    chunk object rewritten with one byte flipped (through boto3, the outside view) is named."""
    store = "s3://technomap/integrity/tiny.zarr"
    run_study(tiny(), store, client)
    assert cli("verify", store).output.strip().endswith("all verified")
    s3 = s3_server.client()
    (key,) = [k for k in s3_server.objects("technomap", "integrity/tiny.zarr/snr_peak/c")]
    data = bytearray(s3.get_object(Bucket="technomap", Key=key)["Body"].read())
    data[len(data) // 2] ^= 0x5A
    s3.put_object(Bucket="technomap", Key=key, Body=bytes(data))
    res = cli("verify", store)
    assert res.exit_code == 1 and "array snr_peak:" in res.output, res.output
    one_line_refusal(cli("answer", store), "snr_peak")
