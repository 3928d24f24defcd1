"""The Python package against the command line (the same numbers), its errors, sweeps, a sweep
on a 2-worker loopback Dask cluster, and Ctrl-C.

The command-line binary is ``target/release/occtrack`` of this repository (built by CI before
these tests), or ``$OCCTRACK_BIN``.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import occtrack

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("OCCTRACK_BIN", ROOT / "target" / "release" / "occtrack"))


def cli(*args):
    if not BIN.exists():
        pytest.fail(f"the occtrack binary is not built at {BIN} (cargo build --release, or set OCCTRACK_BIN)")
    out = subprocess.run([str(BIN), *args], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_run_episode_gives_the_numbers_of_occtrack_run(tmp_path):
    r = occtrack.run_episode(occtrack.Scenario(), planner="robust", seed=3, steps=120, timing=False)
    cli("run", "--steps", "120", "--seed", "3", "--no-timing", "--out", str(tmp_path / "run"))
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    for key in ["mean_error_m", "max_error_m", "mean_target_trace", "mean_target_nees", "collisions", "lost_target"]:
        assert r["summary"][key] == summary[key], key
    # The arrays are the episode's: the summary's mean error is their mean.
    assert r["error"].shape == (120,) and r["quadrotors"].shape == (120, 3, 3)
    assert abs(r["error"].mean() - r["summary"]["mean_error_m"]) <= 1e-12
    est_err = np.linalg.norm(r["estimate"] - r["target"], axis=1)
    assert np.allclose(est_err, r["error"], rtol=0, atol=1e-12)
    # The same seed gives the same episode; another seed another one.
    again = occtrack.run_episode(occtrack.Scenario(), seed=3, steps=120, timing=False)
    assert np.array_equal(again["estimate"], r["estimate"])
    other = occtrack.run_episode(occtrack.Scenario(), seed=4, steps=120, timing=False)
    assert not np.array_equal(other["estimate"], r["estimate"])


def test_visibility_matches_the_command_line(tmp_path):
    quads, target = [[0.0, 0.0, 2.0], [0.6, 0.1, 1.5], [-0.5, 0.4, 2.4]], [0.2, -0.1]
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"quadrotors": quads, "target": target}))
    expected = json.loads(cli("visibility", "--scene", str(scene)))
    assert occtrack.visibility(occtrack.Scenario(), quads, target) == expected
    assert len(expected["pairs"]) > 5


def test_plan_gives_the_response_of_occtrack_plan(tmp_path):
    # A belief from a short episode's end: the true state, with the initial covariance.
    r = occtrack.run_episode(occtrack.Scenario(), seed=1, steps=20, timing=False)
    q = r["quadrotor_estimates"][-1]
    t = r["estimate"][-1]
    mean = [float(v) for v in q.reshape(-1)] + [float(t[0]), float(t[1]), 0.1, 0.0]
    dim = len(mean)
    cov = [[(0.01 if i == j else 0.0) for j in range(dim)] for i in range(dim)]
    request = {"belief": {"mean": mean, "covariance": cov}, "step": 20}
    path = tmp_path / "request.json"
    path.write_text(json.dumps(request))
    for planner in ["robust", "hausman2016", "hold"]:
        expected = json.loads(cli("plan", "--request", str(path), "--planner", planner))
        got = occtrack.plan(occtrack.Scenario(), request, planner=planner)
        # Planner wall times differ; everything else is the same.
        for d in (expected, got):
            d.pop("plan_time_ms", None)
        assert got == expected, planner
    assert len(expected["controls_mps"]) >= 1
    with pytest.raises(ValueError, match="covariance"):
        occtrack.plan(occtrack.Scenario(), {"belief": {"mean": mean, "covariance": cov[:-1]}})


def test_scenarios_from_dict_and_toml_and_one_setting():
    s = occtrack.Scenario.from_dict({"team": {"count": 5}, "sensor": {"fov_x_deg": 30.0}})
    d = s.to_dict()
    assert d["team"]["count"] == 5 and d["sensor"]["fov_x_deg"] == 30.0
    assert occtrack.Scenario.from_toml(s.to_toml()) == s
    assert s.with_setting("team.count", 3).to_dict()["team"]["count"] == 3
    assert s != occtrack.Scenario()


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: occtrack.Scenario().with_setting("sensor.fov_x_deg", -5), "sensor.fov_x_deg"),
        (lambda: occtrack.Scenario.from_dict({"team": {"count": 0}}), "team.count"),
        (lambda: occtrack.Scenario().with_setting("sensor.nope", 1), "sensor.nope"),
    ],
)
def test_bad_settings_raise_with_the_field_named(make, field):
    with pytest.raises(occtrack.SettingsError) as e:
        make()
    assert e.value.field == field and field in str(e.value)
    assert isinstance(e.value, ValueError)


def test_a_parse_error_is_a_settings_error():
    with pytest.raises(occtrack.SettingsError) as e:
        occtrack.Scenario.from_dict({"team": {"count": "many"}})
    assert e.value.field is None and "count" in str(e.value) and "many" in str(e.value)


def test_a_bad_planner_is_a_value_error():
    with pytest.raises(ValueError, match="nope"):
        occtrack.run_episode(occtrack.Scenario(), planner="nope", steps=5)


SETTINGS = [("sensor.fov_x_deg", [30, 50]), ("team.count", [2, 3])]


def test_a_sweep_matches_the_command_line_and_resumes(tmp_path):
    s = occtrack.Scenario().with_setting("simulation.steps", 30)
    out = tmp_path / "py"
    first = occtrack.sweep(s, str(out), settings=SETTINGS, planners=["hausman2016", "robust"], runs=2)
    assert first["ran"] == 16 and first["resumed"] == 0
    again = occtrack.sweep(s, str(out), settings=SETTINGS, planners=["hausman2016", "robust"], runs=2)
    assert again["ran"] == 0 and again["resumed"] == 16
    cli("sweep", "--set", "sensor.fov_x_deg=30,50", "--set", "team.count=2,3", "--planners", "hausman2016,robust",
        "--runs", "2", "--steps", "30", "--no-timing", "--out", str(tmp_path / "cli"))
    for f in ["sweep.csv", "cells.csv"]:
        assert (out / f).read_bytes() == (tmp_path / "cli" / f).read_bytes(), f


def test_a_sweep_on_a_two_worker_loopback_dask_cluster_equals_the_local_one(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    s = occtrack.Scenario().with_setting("simulation.steps", 30)
    local = tmp_path / "local"
    occtrack.sweep(s, str(local), settings=SETTINGS, planners=["hausman2016", "robust"], runs=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster, distributed.Client(cluster) as client:
        merged = occtrack.dask_sweep(client, s, str(tmp_path / "dask"), settings=SETTINGS,
                                     planners=["hausman2016", "robust"], runs=2)
    assert merged["runs"] == 16
    shards = sorted(p.name for p in (tmp_path / "dask-shards").iterdir())
    assert shards == ["1-of-2", "2-of-2"]
    for f in ["sweep.csv", "cells.csv"]:
        assert (tmp_path / "dask" / f).read_bytes() == (local / f).read_bytes(), f


def test_ctrl_c_interrupts_a_sweep_and_keeps_its_finished_runs(tmp_path):
    out = tmp_path / "sweep"
    code = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); import occtrack; "
        "print('ready', flush=True); "
        "occtrack.sweep(occtrack.Scenario().with_setting('simulation.steps', 1500), sys.argv[1], "
        "settings=[('team.count', [2])], runs=6, jobs=1)"
    )
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "ready"
    journal = out / "runs.csv"
    start = time.time()
    while (not journal.exists() or len(journal.read_text().splitlines()) < 2) and time.time() - start < 60:
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "KeyboardInterrupt" in err and "runs.csv" in err, err
    done = len(journal.read_text().splitlines()) - 1
    assert 1 <= done < 6, f"{done} runs: the sweep was not interrupted"
    # Resumed, it runs only the rest.
    s = occtrack.Scenario().with_setting("simulation.steps", 1500)
    again = occtrack.sweep(s, str(out), settings=[("team.count", [2])], runs=6, jobs=1)
    assert again["resumed"] == done and again["ran"] == 6 - done


def test_ctrl_c_interrupts_a_long_episode():
    # Python's own Ctrl-C handler, as in an interactive session: a child of a background shell
    # (CI started with `&`) inherits SIGINT ignored, and Python then installs no handler.
    code = (
        "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); import occtrack; "
        "print('ready', flush=True); occtrack.run_episode(occtrack.Scenario(), steps=200000)"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(1.0)
    start = time.time()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode != 0 and "KeyboardInterrupt" in err, err
    assert time.time() - start < 10
