"""The rendezvous schedule: a keyed PRF of the secret alone, the meeting points on eq. (9)'s ellipsoid,
and where the secret may come from."""

from __future__ import annotations

import hashlib
import hmac
import math

import pytest

import hail
from hail_algorithms.aggregation import AggregationParams
from hail_algorithms.aggregation.schedule import DOMAIN, Schedule, edge_frame, meeting_point, uniforms
from hail_algorithms.aggregation.secret import SecretUnavailable, load_secret

SECRET = b"a shared secret of thirty-two by"


def test_every_holder_of_the_secret_derives_the_same_schedule():
    a = Schedule(bytes(SECRET), 4, 0.5, 0.0, 1.0)
    b = Schedule(bytearray(SECRET), 4, 0.5, 0.0, 1.0)  # another vehicle, another copy of the bytes
    assert a.first(200) == b.first(200)
    assert b[150] == a[150]  # in any order of asking


def test_a_different_secret_gives_a_different_schedule():
    a = Schedule(SECRET, 4, 0.5, 0.0, 1.0).first(50)
    b = Schedule(SECRET[:-1] + b"x", 4, 0.5, 0.0, 1.0).first(50)
    assert sum(x.theta != y.theta for x, y in zip(a, b)) == 50
    assert sum(x.phi != y.phi for x, y in zip(a, b)) == 50
    assert sum(x.wait_s != y.wait_s for x, y in zip(a, b)) == 50


def test_the_draws_are_hmac_sha256_of_the_rendezvous_index():
    digest = hmac.new(SECRET, DOMAIN + (7).to_bytes(8, "big"), hashlib.sha256).digest()
    u = uniforms(SECRET, 7)
    assert u[0] == int.from_bytes(digest[:6], "big") / 2**48
    assert u[3] == int.from_bytes(digest[18:24], "big") / 2**48
    rv = Schedule(SECRET, 4, 0.5, 0.2, 1.2)[7]
    assert rv.theta == pytest.approx(-math.pi / 2 + math.pi * u[0])
    assert rv.phi == pytest.approx(-math.pi + 2 * math.pi * u[1])
    assert rv.r_scale == pytest.approx(0.5 + 0.5 * u[2])
    assert rv.wait_s == pytest.approx(0.2 + 1.0 * u[3])


def test_the_draws_cover_the_papers_ranges_and_the_edges_go_round():
    rvs = Schedule(SECRET, 4, 0.5, 0.0, 1.0).first(2000)
    assert all(-math.pi / 2 <= r.theta < math.pi / 2 and -math.pi <= r.phi < math.pi for r in rvs)
    assert all(0.5 <= r.r_scale <= 1.0 and 0.0 <= r.wait_s <= 1.0 for r in rvs)
    assert min(r.theta for r in rvs) < -1.5 and max(r.theta for r in rvs) > 1.5
    assert [r.edge for r in rvs[:8]] == [(rvs[0].edge + k) % 4 for k in range(8)]
    mean_phi = sum(r.phi for r in rvs) / len(rvs)
    assert abs(mean_phi) < 0.15  # uniform over [-pi, pi)


@pytest.mark.parametrize("a, b", [((0, 0, 1.5), (1.25, 0, 1.5)), ((1.25, 0, 1.5), (1.25, 0.75, 1.5)),
                                  ((3, 2, 1), (0, 0, 1))])
def test_meeting_points_lie_on_the_edges_ellipsoid(a, b):
    ex, ey, ez = edge_frame(a, b)
    r = math.dist(a, b) / 2
    c = [(a[i] + b[i]) / 2 for i in range(3)]
    for rv in Schedule(SECRET, 4).first(100):
        p = meeting_point(a, b, rv.theta, rv.phi, r)
        d = [p[i] - c[i] for i in range(3)]
        u, v, w = (sum(d[i] * e[i] for i in range(3)) for e in (ex, ey, ez))
        assert (u / r) ** 2 + (v / (0.5 * r)) ** 2 + (w / (0.2 * r)) ** 2 == pytest.approx(1.0)
    assert ez[2] == pytest.approx(1.0)  # a level edge: the minor axis c is vertical
    # theta = 0, phi = pi/2: the end of the major axis, at vertex b
    assert meeting_point(a, b, 0.0, math.pi / 2, r) == pytest.approx(b)


def test_the_secret_comes_from_a_file_or_the_environment(tmp_path, monkeypatch):
    f = tmp_path / "secret"
    f.write_bytes(SECRET + b"\n")
    assert load_secret(str(f)) == SECRET
    monkeypatch.setenv("MY_SECRET", "sixteen bytes or more")
    assert load_secret(None, "MY_SECRET") == b"sixteen bytes or more"
    monkeypatch.delenv("MY_SECRET")
    with pytest.raises(SecretUnavailable, match="MY_SECRET"):
        load_secret(None, "MY_SECRET")
    monkeypatch.setenv("MY_SECRET", "short")
    with pytest.raises(SecretUnavailable, match="at least 16"):
        load_secret(None, "MY_SECRET")
    with pytest.raises(SecretUnavailable, match="cannot read"):
        load_secret(str(tmp_path / "missing"))


def test_the_config_file_cannot_hold_the_secret():
    with pytest.raises(ValueError, match="secret"):
        AggregationParams(secret="in the config")  # no such key: only where to find it
    assert set(AggregationParams.model_fields) >= {"secret_file", "secret_env"}
    assert "secret" not in AggregationParams.model_fields


def test_a_run_without_a_secret_fails_and_says_where_to_put_one(monkeypatch):
    from hail_algorithms.experiments.aggregation.scenarios import scenario_config

    monkeypatch.delenv("NO_SUCH_SECRET_VARIABLE", raising=False)
    cfg = scenario_config(size_m=(1.25, 0.75), altitude_m=1.5, seed=1, secret_env="NO_SUCH_SECRET_VARIABLE")
    result = hail.run(hail.parse_config(cfg), stop_on_signals=False)
    assert result.stopped_by == "error"
    assert "NO_SUCH_SECRET_VARIABLE" in result.error
