"""``POST /spheres``: the integrating-sphere inversion (``fluorosim sphere``) as a service job (issue 16).

A one-row file cut from tests/data/sphere/il_A.rxt (its header and its last row) runs on a real worker with a small
emulator; its result must hold the row's posterior (medians finite and inside the prior box of the row's
emulator), equal the in-process inversion of the same file and seed (:func:`service.jobs.run_sphere`, README
"Reproducibility"), and agree with IAD's estimate for that row (tests/data/sphere/il_A.iad.txt, iad 4-0-0, see
tests/data/sphere/SOURCES.md) by the criterion of tests/simulator/test_sphere_inverse.py: median within 5% or
IAD's value inside the 95% interval. A malformed file is 422 naming the line and the value; another key's job is
404.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from service_support import make_settings, started, wait_for

from service.jobs import run_sphere
from service.keys import KeyStore
from service.migrate import open_engine
from service.schemas import SphereCreate

DATA = Path(__file__).resolve().parents[1] / "data" / "sphere"
LINES = (DATA / "il_A.rxt").read_text().splitlines()
LEGEND = LINES.index("#Vr\tVt\tVcol")
ONE_ROW = "\n".join(LINES[: LEGEND + 1] + [LINES[-1]]) + "\n"
"""il_A.rxt's header and its last row (M_R 0.16653, M_T 0.51121, M_U 0.18639): row 10 of il_A.iad.txt."""
IAD_ROW_10 = {"mu_a_per_cm": 1.146, "mu_s_prime_per_cm": 6.094, "g": 0.5867}
"""il_A.iad.txt row 10: mu_a 0.1146 /mm, mu_s' 0.6094 /mm, g 0.5867 (iad 4-0-0 on il_A.rxt)."""
SMALL = {"photons": 10_000, "design_points": 16, "holdout_points": 2, "max_steps": 600, "seed": 1}
"""A small emulator (16 + 2 simulations of 10^4 photons, about 5 s); its measured hold-out error widens the
posterior accordingly."""


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    """A service with one worker, authentication required, keys alice and bob (submit) and reader (read)."""
    tmp = tmp_path_factory.mktemp("service-sphere")
    settings = make_settings(tmp, auth="required", workers=1)
    keys = KeyStore(open_engine(settings.database_url))
    k = {name: keys.create(name, scope)[1] for name, scope in
         (("alice", "submit"), ("bob", "submit"), ("reader", "read"))}
    with started(settings) as c:
        yield c, k


def wait_job_as(c, job_id: str, key: str) -> dict:
    """Poll ``GET /jobs/{id}`` with ``key`` until the job has finished."""
    return wait_for(lambda: (j := c.get(f"/jobs/{job_id}", headers=bearer(key)).json())["status"] in
                    ("succeeded", "failed", "cancelled") and j, 180, what=f"job {job_id}")


def _without_timings(x):
    if isinstance(x, dict):
        return {key: _without_timings(v) for key, v in x.items() if "elapsed" not in key and key != "threads"}
    if isinstance(x, list):
        return [_without_timings(v) for v in x]
    return x


def test_a_sphere_job_inverts_a_row_on_the_worker(svc):
    c, k = svc
    alice = bearer(k["alice"])
    r = c.post("/spheres", json={"rxt": ONE_ROW, **SMALL}, headers=alice)
    assert r.status_code == 202, r.text
    assert r.headers["Location"] == f"/jobs/{r.json()['id']}" and r.json()["kind"] == "sphere"
    job_id = r.json()["id"]
    job = wait_job_as(c, job_id, k["alice"])
    assert job["status"] == "succeeded", job
    assert job["stage"] == "rows" and job["progress"] == 1.0
    body = c.get(f"/jobs/{job_id}/result", headers=alice).json()
    assert body["kind"] == "sphere"
    summary = body["result"]
    assert summary["file"] == "rxt" and summary["fitted_parameters"] == ["mu_a", "mu_s_prime", "g"]
    assert len(summary["rows"]) == 1
    row = summary["rows"][0]
    assert row["measured"] == {"M_R": 0.16653, "M_T": 0.51121, "M_U": 0.18639}
    box = summary["emulators"][row["diagnostics"]["emulator"]]["boxes"][-1]
    for p in ("mu_a_per_cm", "mu_s_prime_per_cm", "g"):
        q = row[p]
        assert all(math.isfinite(q[x]) for x in ("p2_5", "median", "p97_5")), (p, q)
        assert box[p][0] <= q["p2_5"] <= q["median"] <= q["p97_5"] <= box[p][1], (p, q, box[p])
        ref = IAD_ROW_10[p]
        assert abs(q["median"] / ref - 1) < 0.05 or q["p2_5"] <= ref <= q["p97_5"], (p, q, ref)
    # the photons the emulator ran (16 at 10^4, 2 hold-out at 2 x 10^4 per build), charged to the key
    builds = sum(len(e["boxes"]) for e in summary["emulators"])
    assert summary["photons"] == builds * 10_000 * (16 + 2 * 2)
    assert summary["medium"] is None and summary["medium_skipped"] == "the rows have no wavelengths"
    # the same file, options and seed in this process: the same posterior
    here = run_sphere(SphereCreate(rxt=ONE_ROW, **SMALL).model_dump_json(), lambda *a: None, lambda: False)
    assert _without_timings(here) == _without_timings(json.loads(json.dumps(summary)))
    # an identical submission is the finished job
    again = c.post("/spheres", json={"rxt": ONE_ROW, **SMALL}, headers=alice)
    assert again.status_code == 200 and again.json()["id"] == job_id and again.json()["cached"] is True


def test_a_malformed_sphere_file_is_422_naming_the_line_and_the_value(svc):
    c, k = svc
    alice = bearer(k["alice"])
    wall = next(i for i, line in enumerate(LINES) if "Reflectance of the sphere wall" in line)
    bad = "\n".join(LINES[:wall] + ["1.5        # Reflectance of the sphere wall"] + LINES[wall + 1:])
    r = c.post("/spheres", json={"rxt": bad}, headers=alice)
    assert r.status_code == 422, r.text
    (item,) = r.json()["errors"]
    assert item["field"] == "rxt"
    assert item["message"] == f"rxt line {wall + 1}: reflectance sphere wall reflectance = 1.5 must be in (0, 1)"
    r = c.post("/spheres", json={"rxt": ONE_ROW.replace("0.16653", "0.1x653")}, headers=alice)
    assert r.status_code == 422 and "'0.1x653' is not a number" in r.json()["errors"][0]["message"]
    assert f"line {len(LINES[:LEGEND + 1]) + 1}" in r.json()["errors"][0]["message"]
    # only M_R: nothing to invert
    count = next(i for i, line in enumerate(LINES) if "Number of measurements" in line)
    r = c.post("/spheres", json={"rxt": "\n".join(LINES[:count] + ["1", "0.2"])}, headers=alice)
    assert r.status_code == 422 and "needs M_R and M_T" in r.json()["errors"][0]["message"], r.text
    # the options, with their limits
    r = c.post("/spheres", json={"rxt": ONE_ROW, "sigma_abs": 0, "sigma_rel": 0}, headers=alice)
    assert r.status_code == 422 and "must not both be 0" in r.text
    r = c.post("/spheres", json={"rxt": ONE_ROW, "photons": 5_000_000}, headers=alice)
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "photons"
    assert "FLUOROSIM_MAX_PHOTONS" in r.json()["errors"][0]["message"]
    r = c.post("/spheres", json={"rxt": ONE_ROW, "g": 1.0}, headers=alice)
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "g"
    r = c.post("/spheres", content=json.dumps({"rxt": ONE_ROW}), headers={**alice, "Content-Type": "text/plain"})
    assert r.status_code == 415


def test_a_sphere_job_needs_submit_and_is_not_disclosed_to_another_key(svc):
    c, k = svc
    r = c.post("/spheres", json={"rxt": ONE_ROW, **SMALL}, headers=bearer(k["reader"]))
    assert r.status_code == 403 and "needs 'submit'" in r.json()["detail"]
    job = c.post("/spheres", json={"rxt": ONE_ROW, **SMALL, "seed": 2}, headers=bearer(k["alice"])).json()["id"]
    for path in (f"/jobs/{job}", f"/jobs/{job}/result"):
        assert c.get(path, headers=bearer(k["bob"])).status_code == 404, path
    assert c.post(f"/jobs/{job}/cancel", json={}, headers=bearer(k["bob"])).status_code == 404
    r = c.post(f"/jobs/{job}/cancel", json={}, headers=bearer(k["alice"]))
    assert r.status_code in (200, 202), r.text
    end = wait_job_as(c, job, k["alice"])
    assert end["status"] == "cancelled", end
