"""Fresh plants (#31): sweep.py --random-plants, the start scenario, the quick gauntlet's
fresh-plants row (its draw recorded and reused on a resume, compared by falls only)."""

import importlib.util
import json
import os
import sys
from types import SimpleNamespace

import pytest
from example_runs import run_in_process, run_script

from harness import sweeps

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load(name: str, path: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


g = _load("gauntlet_fresh_under_test", os.path.join(REPO, "benchmarks", "gauntlet.py"))
sweep = _load("sweep_fresh_under_test", os.path.join(REPO, "examples", "sweep.py"))


def test_the_draw_is_reproducible_distinct_and_in_range():
    a = sweeps.draw_plant_seeds(50, 123)
    assert a == sweeps.draw_plant_seeds(50, 123) and len(set(a)) == 50
    assert all(10**4 <= s < 10**7 for s in a)
    assert a != sweeps.draw_plant_seeds(50, 124)
    assert sweeps.draw_plant_seeds(5, 123) == a[:5]            # a smaller draw of the same seed is its head
    assert not set(a) & set(range(20)) and not set(a) & set(range(100, 110))   # no named seed
    with pytest.raises(ValueError, match="--random-plants"):
        sweeps.draw_plant_seeds(0, 1)
    assert sweeps.clock_seed() != 0 and 0 < sweeps.clock_seed() < 2**32


def _args(**kw):
    base = dict(random_plants=None, draw_seed=None, seed=0, each_factor=False, plant_seeds=None)
    return SimpleNamespace(**{**base, **kw})


def test_the_draw_seed_comes_from_draw_seed_then_seed_then_the_clock():
    args = _args(random_plants=4, draw_seed=9)
    d = sweep.random_plants(args, ["--random-plants", "4", "--draw-seed", "9"])
    assert d["source"] == "--draw-seed" and d["draw_seed"] == 9 and args.plant_seeds == sweeps.draw_plant_seeds(4, 9)
    args = _args(random_plants=4, seed=9)
    d = sweep.random_plants(args, ["--random-plants", "4", "--seed", "9"])
    assert d["source"] == "--seed" and d["plant_seeds"] == sweeps.draw_plant_seeds(4, 9)
    args = _args(random_plants=4)
    d = sweep.random_plants(args, ["--random-plants", "4"])
    assert d["source"] == "clock" and d["plant_seeds"] == sweeps.draw_plant_seeds(4, d["draw_seed"])
    assert sweep.random_plants(_args(), []) is None
    for argv, kw in ((["--random-plants", "2", "--plants", "3"], {}), (["--random-plants", "2", "--first-plant=5"], {}),
                     (["--random-plants", "2"], {"each_factor": True}), (["--draw-seed", "3"], {"draw_seed": 3})):
        with pytest.raises(ValueError):
            sweep.random_plants(_args(random_plants=None if "--draw-seed" in argv else 2, **kw), argv)


def test_the_start_scenario_is_the_first_plateau_of_e1_and_groups_name_their_seeds():
    assert sweeps.scenario_args("start", 10.0) == ["--profile", "0:0:10"]
    assert sweeps.scenario_args("e1", 10.0)[1].startswith("0:0:10,")
    assert "start" in sweeps.SCENARIOS

    def rec(plant_seed, fell):
        return {"labels": {"controller": "hlip", "scenario": "start", "factor": "all", "plant": f"plant{plant_seed}",
                           "plant_seed": plant_seed}, "status": "fell" if fell else "completed", "fell": fell,
                "sim_time_s": 2.3 if fell else 11.5, "plateaus": [], "command": "walk.py"}

    (group,) = sweeps.report([rec(50000, True), rec(40000, False), rec(60000, True)])
    assert group["falls"] == 2 and group["plant_seeds"] == [40000, 50000, 60000]
    assert group["fell_plant_seeds"] == [50000, 60000]


def test_bad_random_plant_options_are_one_line_errors(tmp_path):
    for k, (bad, msg) in enumerate(((["--random-plants", "3", "--plants", "4"], "--random-plants"),
                                    (["--draw-seed", "4"], "--draw-seed"), (["--random-plants", "0"], "--random-plants"))):
        # (the first in a child process, the others in this one)
        res = (run_script if k == 0 else run_in_process)("sweep", *bad, "--out", str(tmp_path / "x"))
        assert res.returncode == 2 and msg in res.stderr and len(res.stderr.strip().splitlines()) == 1, (bad, res.stderr)


# ---------------------------------------------------------------- the gauntlet's row
def test_the_fresh_row_draws_once_per_folder_and_reuses_it(tmp_path):
    a = g.fresh_draw(str(tmp_path / "g1"))
    assert a["source"] == "clock" and len(a["plant_seeds"]) == g.FRESH_PLANTS
    assert g.fresh_draw(str(tmp_path / "g1")) == a                   # a resume keeps the draw
    b = g.fresh_draw(str(tmp_path / "g2"), 77)
    assert b["source"] == "--fresh-seed" and b["plant_seeds"] == sweeps.draw_plant_seeds(g.FRESH_PLANTS, 77)
    with pytest.raises(SystemExit):
        g.fresh_draw(str(tmp_path / "g2"), 78)                        # another seed on that folder: refused
    (fresh,) = [s for s in g.quick_scenarios(b["plant_seeds"]) if s.name == "fresh-plants"]
    specs = g.make_specs([fresh], str(tmp_path / "g2"), None)
    assert len(specs) == g.FRESH_PLANTS and {s.labels["controller"] for s in specs} == {"adaptive-state"}
    assert all(("--profile", g.FRESH_START) == s.argv[4:6] and s.argv[6:8] == ("--plant-seed", s.labels["variant"][5:])
               for s in specs)
    assert "fresh-plants" in g.scenario_names(True)


def _rec(seed, fell, pitch=5.0):
    q = {"pelvis_pitch_max_deg": pitch}
    return {"status": "fell" if fell else "completed", "fell": fell, "sim_time_s": 2.0 if fell else 5.5,
            "wall_time_s": 6.0, "plateaus": [], "quality": q, "out": f"/nonexistent/{seed}", "command": "walk.py",
            "labels": {"scenario": "fresh-plants", "controller": "adaptive-state", "engine": "mujoco",
                       "run": f"fresh-plants-plant{seed}", "variant": f"plant{seed}", "kind": "fresh"}}


def test_the_fresh_row_records_its_seeds_and_compares_by_falls_only():
    row = g.group_row(("fresh-plants", "adaptive-state", "mujoco"), [_rec(20000, True), _rec(30000, False, 40.0)])
    assert row["plant_seeds"] == [20000, 30000] and row["fell_plant_seeds"] == [20000] and row["kind"] == "fresh"
    base = g.group_row(("fresh-plants", "adaptive-state", "mujoco"), [_rec(50000, False), _rec(60000, False)])
    assert [f["what"] for f in g.compare_row(row, base)] == ["falls"]   # its pitch of 40 deg is not compared
    fewer = g.group_row(("fresh-plants", "adaptive-state", "mujoco"), [_rec(1, False, 40.0), _rec(2, False, 40.0)])
    assert g.compare_row(fewer, base) == []


# ---------------------------------------------------------------- through the real engine
@pytest.mark.slow
def test_a_fresh_draw_through_the_real_engine(tmp_path):
    """Two fresh plants, the start scenario cut to 2.2 s, H-LIP: the seeds drawn by --draw-seed are
    those run, recorded in report.json, and a resume with another draw seed is refused."""
    out = str(tmp_path / "fresh")
    common = ["--random-plants", "2", "--controllers", "hlip", "--scenarios", "start", "--duration", "2.2",
              "--jobs", "1", "--no-progress", "--no-plot", "--out", out]
    res = run_script("sweep", *common, "--draw-seed", "5")
    assert res.returncode == 0, res.stderr[-3000:]
    seeds = sweeps.draw_plant_seeds(2, 5)
    assert " ".join(map(str, seeds)) in res.stdout
    with open(os.path.join(out, "report.json")) as fh:
        rep = json.load(fh)
    assert rep["plant_draw"]["plant_seeds"] == seeds and rep["plant_draw"]["draw_seed"] == 5
    (group,) = rep["groups"]
    assert group["scenario"] == "start" and group["plant_seeds"] == sorted(seeds) and group["runs"] == 2
    assert 0 <= group["falls"] <= 2 and len(group["fell_plant_seeds"]) == group["falls"]
    assert sorted(os.listdir(os.path.join(out, "runs"))) == sorted(f"start-hlip-plant{s}" for s in seeds)
    again = run_script("sweep", *common, "--draw-seed", "6")
    assert again.returncode == 2 and "plant_draw" in again.stderr
