"""Fuzz the running service from its own OpenAPI schema: no request may get a 5xx.

Schemathesis generates requests for every operation (valid and invalid parameters and spec
bodies from the CampaignSpec schema) against a real ``technomap serve`` on loopback with an
embedded one-worker LocalCluster. Tight limits keep the valid specs it finds tiny. A second,
hypothesis-only test mutates the example spec field by field (deep, type-confused values),
which reaches the validators and the planner more often than schema-driven generation.
"""
from __future__ import annotations

import json
import os

import hypothesis.strategies as st
import pytest
from hypothesis import HealthCheck, given, settings

from test_service_support import Service, small_spec

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(900)]
#: examples per operation; the default keeps the suite fast, CI nightly can raise it
EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "6"))
LIMITS = {"TECHNOMAP_MAX_BLOCKS": "2", "TECHNOMAP_MAX_PIXELS": "200000", "TECHNOMAP_MAX_JOBS": "1",
          "TECHNOMAP_N_WORKERS": "1", "TECHNOMAP_MAX_QUEUED": "20"}


@pytest.fixture(scope="module")
def fuzz_service(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("fuzz") / "data", env=LIMITS).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def api_schema(fuzz_service):
    schemathesis = pytest.importorskip("schemathesis")
    return schemathesis.openapi.from_url(fuzz_service.url + "/openapi.json")


try:
    import schemathesis

    schema = schemathesis.pytest.from_fixture("api_schema")
except ImportError:  # pragma: no cover - schemathesis is a dev extra
    schema = None

if schema is not None:
    @schema.parametrize()
    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    def test_openapi_fuzz_never_5xx(case, fuzz_service):
        response = case.call(base_url=fuzz_service.url, timeout=60)
        assert response.status_code < 500, (case.method, case.formatted_path, case.body, response.text[:500])
else:  # pragma: no cover
    def test_openapi_fuzz_never_5xx():
        pytest.skip("schemathesis is not installed (pip install schemathesis)")


_scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                     st.integers(0, 4), st.floats(0.01, 60), st.sampled_from(["distant", "moon", "ground", "snr", "none",
                                                                              "ylm", "gaussian", "delta", "SKA1-Mid"]),
                     st.text(max_size=30), st.sampled_from(["1e400", "nan", "inf", "-1 km", "3 GHz", "10 lyr",
                                                            "2027-13-45", "../../etc/passwd", "1 m/s", "2,1,re"]))
_json = st.recursive(_scalars, lambda c: st.one_of(st.lists(c, max_size=3), st.dictionaries(st.text(max_size=8), c,
                                                                                              max_size=3)), max_leaves=6)


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


_EXAMPLE = small_spec(nights=1, channels=20)
_FIELDS = sorted(set(_paths(_EXAMPLE)) | {("observer", "telescope"), ("target", "name"), ("target", "orbit"),
                                          ("transmitters", "ylm"), ("observation", "channel_width"),
                                          ("noise", "eirp_total")})


@settings(max_examples=3 * EXAMPLES, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(edits=st.lists(st.tuples(st.sampled_from(_FIELDS), _json), min_size=1, max_size=3))
def test_spec_mutations_never_5xx(fuzz_service, edits):
    spec = json.loads(json.dumps(_EXAMPLE))
    for path, value in edits:
        node = spec
        for key in path[:-1]:
            if not isinstance(node.get(key), dict):
                node[key] = {}
            node = node[key]
        node[path[-1]] = value
    with fuzz_service.http() as h:
        # raw JSON, so NaN and Infinity reach the server too
        r = h.post("/campaigns", content=json.dumps(spec).encode(), headers={"content-type": "application/json"})
    assert r.status_code < 500, (spec, r.text[:500])
    if r.status_code == 422:
        assert all(isinstance(line, str) and ": " in line for line in r.json()["detail"]), r.json()
