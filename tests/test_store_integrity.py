"""Damaged campaign stores: flipped, deleted, swapped and truncated chunks are found and never stacked.

The reference for every check is the store as it was before the damage (the bytes a correct
run wrote), and the damage is done on disk to the chunk files, the way a failing disk, an
operator or a bad copy would do it.
"""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from mission.campaign.blocks import block_payload, block_task
from mission.campaign.planner import plan_campaign
from mission.campaign.spec import CampaignSpec
from mission.campaign.stacking import stack_partial
from mission.campaign.store import prepare_store, store_report
from mission.cli import main
from workers import campaign_store as cs

SPEC = {
    "name": "integrity-test", "seed": 11,
    "target": {"orbit": "none", "planet": {"tilt": 15}},
    "observer": {"kind": "distant", "sefd": 1.7},
    "observation": {"nights": 6, "time_step": 23.9344696 * 3600 / 120, "channels": 40},
    "noise": {"kind": "snr", "snr": 5},
}


def chunk(store, block, array="power"):
    path = os.path.join(store, array, "c", str(block), "0", "0")
    return path if array == "power" else os.path.join(store, array, "c", str(block))


def damage(store):
    """Flip a byte of block 1, delete block 2, copy block 0 over block 3, truncate block 4."""
    flip(chunk(store, 1))
    os.remove(chunk(store, 2))
    shutil.copyfile(chunk(store, 0), chunk(store, 3))
    p = Path(chunk(store, 4))
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return {1, 2, 3, 4}


def flip(path, where=None):
    p = Path(path)
    raw = bytearray(p.read_bytes())
    raw[len(raw) // 2 if where is None else where] ^= 0x01
    p.write_bytes(bytes(raw))


@pytest.fixture(scope="module")
def plan():
    return plan_campaign(CampaignSpec.model_validate(SPEC))


@pytest.fixture(scope="module")
def reference(plan, tmp_path_factory):
    """A complete store written block by block without Dask (same task function as the cluster)."""
    store = str(tmp_path_factory.mktemp("ref") / "ref.zarr")
    prepare_store(plan, store)
    for b in plan.blocks:
        block_task(store, block_payload(plan, b))
    return store


def power(store):
    return zarr.open_group(store, mode="r")["power"][:]


def test_chunks_carry_checksums(reference):
    codecs = json.loads(Path(reference, "power", "zarr.json").read_text())["codecs"]
    assert codecs[-1]["name"] == "crc32c"
    assert any(c["name"] == "zstd" and c["configuration"]["checksum"] for c in codecs)


def test_resume_finds_every_kind_of_damage_and_recomputes_bitwise(plan, reference, tmp_path):
    store = str(tmp_path / "c.zarr")
    shutil.copytree(reference, store)
    expected = damage(store)
    done, damaged = prepare_store(plan, store)
    assert set(damaged) == expected
    assert "unreadable" in damaged[1] and "unreadable" in damaged[4]  # CRC32C catches flip and truncation
    assert "digest" in damaged[2] and "digest" in damaged[3]  # NaN fill and a swapped chunk decode cleanly
    assert sorted(np.flatnonzero(~done)) == sorted(expected)
    for b in sorted(expected):
        block_task(store, block_payload(plan, plan.blocks[b]))
    np.testing.assert_array_equal(power(store), power(reference))  # bitwise, NaN padding included
    assert store_report(store) == (plan.n_blocks, plan.n_blocks, {})


def test_stack_task_refuses_a_damaged_block(plan, reference, tmp_path):
    store = str(tmp_path / "c.zarr")
    shutil.copytree(reference, store)
    shutil.copyfile(chunk(store, 0), chunk(store, 3))
    args = (plan.rest.start, plan.rest.step, plan.rest.n)
    stack_partial(store, 0, 16, args)  # an intact block reads fine
    with pytest.raises(cs.DamagedBlocks) as err:
        stack_partial(store, 3, 16, args)
    assert err.value.blocks == [3] and "\n" not in str(err.value)
    import pickle

    assert pickle.loads(pickle.dumps(err.value)).blocks == [3]  # crosses the Dask worker boundary intact


def test_deleted_digest_or_done_chunk_is_not_trusted(plan, reference, tmp_path):
    store = str(tmp_path / "c.zarr")
    shutil.copytree(reference, store)
    os.remove(chunk(store, 5, "digest"))
    flip(chunk(store, 0, "done"), -1)
    done, damaged = prepare_store(plan, store)
    assert not done[0] and not done[5] and set(damaged) == {5}


def test_a_block_and_its_digest_copied_from_another_block_do_not_verify(plan, reference, tmp_path):
    """The digest binds the block index and the spec hash: before (issue 26) a chunk copied
    together with its digest from another block passed verify and resume."""
    store = str(tmp_path / "c.zarr")
    shutil.copytree(reference, store)
    shutil.copyfile(chunk(store, 0), chunk(store, 3))
    shutil.copyfile(chunk(store, 0, "digest"), chunk(store, 3, "digest"))
    done, damaged = prepare_store(plan, store)
    assert set(damaged) == {3} and "digest" in damaged[3] and not done[3]
    assert cs.store_attrs(reference)["digest_binding"] == cs.DIGEST_BINDING


def test_cli_status_and_verify_name_damaged_blocks(reference, tmp_path):
    store = str(tmp_path / "c.zarr")
    shutil.copytree(reference, store)
    r = CliRunner().invoke(main, ["campaign", "verify", store])
    assert r.exit_code == 0 and "6/6 blocks done, all verified" in r.output
    damage(store)
    r = CliRunner().invoke(main, ["campaign", "status", store])
    assert r.exit_code == 0, r.output
    assert "2/6 blocks done; 4 damaged: 1-4" in r.output
    r = CliRunner().invoke(main, ["campaign", "verify", store])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert "4 damaged block(s): 1-4" in r.output
    for b in (1, 2, 3, 4):
        assert f"block {b}: " in r.output


@pytest.mark.slow
def test_cli_rerun_on_damaged_store_recomputes_and_reproduces_the_map(tmp_path):
    """The real CLI: run, damage four chunks, re-run → exit 0, damaged blocks named, map bitwise as before."""
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(SPEC))
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    cmd = [sys.executable, "-c", "from mission.cli import main; main()", "campaign", "run", str(spec),
           "--out", "c.zarr", "--workers", "1", "--no-plots"]
    r = subprocess.run(cmd, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    store = str(tmp_path / "c.zarr")
    ref_map = zarr.open_group(store, mode="r")["map"]["intensity"][:]
    ref_power = power(store)
    damage(store)
    r = subprocess.run(cmd, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "4 damaged done block(s) failed verification and were recomputed: 1-4" in r.stderr
    assert "4 computed, 2 already done" in r.stdout
    np.testing.assert_array_equal(power(store), ref_power)
    np.testing.assert_array_equal(zarr.open_group(store, mode="r")["map"]["intensity"][:], ref_map)
    # the product groups: a flipped byte in the map, a chunk of the stack deleted, a stack array
    # copied over another's (before, issue 26: 'campaign verify' said all verified)
    verify = [sys.executable, "-c", "from mission.cli import main; main()", "campaign", "verify", "c.zarr"]
    r = subprocess.run(verify, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "groups stack, stack_uncorrected, map verified" in r.stdout, (r.stdout, r.stderr)
    flip(Path(store, "map", "intensity", "c", "0", "0"))
    os.remove(Path(store, "stack", "weight", "c", "0"))
    # (the distant target has no orbit, so its two stacks hold the same numbers: copy across arrays)
    shutil.copyfile(Path(store, "stack", "coverage", "c", "0"), Path(store, "stack_uncorrected", "weight", "c", "0"))
    r = subprocess.run(verify, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert "group map: unreadable chunk in map/intensity" in r.stderr, r.stderr
    assert "group stack: stack/weight differs from its recorded digest" in r.stderr, r.stderr
    assert "group stack_uncorrected: stack_uncorrected/weight differs from its recorded digest" in r.stderr
    assert "damaged group(s): stack, stack_uncorrected, map; re-run the campaign" in r.stderr
    # a re-run rebuilds them: verified again, and the map as before
    r = subprocess.run(cmd, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    r = subprocess.run(verify, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "groups stack, stack_uncorrected, map verified" in r.stdout, (r.stdout, r.stderr)
    np.testing.assert_array_equal(zarr.open_group(store, mode="r")["map"]["intensity"][:], ref_map)
