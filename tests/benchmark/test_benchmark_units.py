"""The grid runner's parts without training: planning cells (the solver axis, settings routing, refusals),
the finished/resume decision, a worker process that dies, the Ray path (with a stand-in ray module) and the
command line's bad-input exits."""

from __future__ import annotations

import json
import sys
import textwrap
import types
from pathlib import Path

import pytest

from cmdp import benchmark
from cmdp.benchmark import CellResult, Grid, cell_state, plan_cells
from cmdp.cli import main
from cmdp.config import save_run_config
from cmdp.errors import BadInputError

TASK = "TinyCMDP-v0"


def test_solver_axis_applies_to_cpo_and_pcpo_only(tmp_path):
    cells = plan_cells(Grid(["ppo", "cpo"], [TASK], [0, 1], ["analytic", "clarabel"]), tmp_path)
    names = sorted(c.name for c in cells)
    assert names == sorted([f"ppo-{TASK}-none-seed0", f"ppo-{TASK}-none-seed1",
                            *(f"cpo-{TASK}-{s}-seed{k}" for s in ("analytic", "clarabel") for k in (0, 1))])
    cpo = next(c for c in cells if c.name == f"cpo-{TASK}-clarabel-seed1")
    assert cpo.train["solver"] == "clarabel" and cpo.train["seed"] == 1
    assert Path(cpo.run_dir) == tmp_path / "runs" / cpo.name
    assert "solver" not in next(c for c in cells if c.algo == "ppo").train


def test_solver_settings_reach_only_the_algorithms_that_take_them(tmp_path):
    """A grid-wide verify_solver goes to the cpo cells and is skipped (and recorded) for ppo, which would
    refuse it (Algorithm.uses_solver), instead of failing ppo's cells."""
    cells = plan_cells(Grid(["ppo", "cpo"], [TASK], settings={"verify_solver": "cvxpy"}), tmp_path)
    ppo, cpo = (next(c for c in cells if c.algo == algo) for algo in ("ppo", "cpo"))
    assert cpo.train["verify_solver"] == "cvxpy" and "verify_solver" not in cpo.skipped_settings
    assert "verify_solver" not in ppo.train and ppo.skipped_settings == ("verify_solver",)
    for cell in (ppo, cpo):
        benchmark.build_configs(cell)  # both validate


def test_settings_reach_the_cells_in_layers(tmp_path):
    grid = Grid(["ppo", "cpo"], [TASK, "SafetyHopperVelocity-v1"], [0], total_steps=4000,
                settings={"update_iters": 3, "steps_per_epoch": 1000, "cost_limit": 10.0},
                task_settings={TASK: {"cost_limit": 1.5, "total_steps": 2000}},
                algo_settings={"cpo": {"target_kl": 0.02}, "ppo": {"update_iters": 5}})
    cells = {(c.algo, c.task): c for c in plan_cells(grid, tmp_path, {"steps_per_epoch": "500"})}
    ppo_tiny, cpo_hop = cells["ppo", TASK], cells["cpo", "SafetyHopperVelocity-v1"]
    assert ppo_tiny.algo_config["update_iters"] == 5  # algo_settings beat settings
    assert ppo_tiny.train["cost_limit"] == 1.5 and ppo_tiny.train["total_steps"] == 2000  # task_settings
    assert ppo_tiny.train["steps_per_epoch"] == "500"  # --set beats the file
    assert cpo_hop.train["cost_limit"] == 10.0 and cpo_hop.train["total_steps"] == 4000
    assert cpo_hop.algo_config == {"target_kl": 0.02}
    assert cpo_hop.skipped_settings == ("update_iters",)  # a first-order setting cpo does not have
    assert ppo_tiny.train["progress_bar"] is False and ppo_tiny.train["tensorboard"] is False


@pytest.mark.parametrize("grid, cli, message", [
    (Grid(["nope"], [TASK]), {}, "unknown algorithm 'nope'; valid: cpo"),
    (Grid(["ppo"], [TASK], solvers=["gurobi"]), {}, "unknown solver backend 'gurobi'; valid: analytic"),
    (Grid(["ppo"], [TASK]), {"update_itres": "2"}, "unknown setting in --set 'update_itres'; valid: act"),
    (Grid(["ppo"], [TASK], settings={"seed": 3}), {}, "'seed' is a grid axis; set it with 'seeds'"),
    (Grid(["ppo"], [TASK], algo_settings={"cpo": {}}), {}, "not in the grid's algos"),
    (Grid(["ppo"], [TASK], algo_settings={"ppo": {"cg_iters": 3}}), {}, "algo_settings['ppo']"),
    (Grid(["ppo"], []), {}, "the grid has no tasks"),
])
def test_bad_grids_are_refused_naming_the_valid_values(tmp_path, grid, cli, message):
    with pytest.raises(BadInputError, match=message.replace("(", r"\(").replace("[", r"\[")):
        plan_cells(grid, tmp_path, cli)


def test_grid_file_and_assignment_parsing(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text('algos = ["ppo"]\ntasks = ["T"]\nworkers = 3\n')
    with pytest.raises(BadInputError, match=r"unknown grid file key\(s\) \['workers'\].*valid: algos"):
        benchmark.load_grid_file(path)
    path.write_text("algos = [")
    with pytest.raises(BadInputError, match="not valid toml"):
        benchmark.load_grid_file(path)
    assert benchmark.parse_assignments(["target-kl=0.01", " a = b=c "]) == {"target_kl": "0.01", "a": "b=c"}
    with pytest.raises(BadInputError, match="valid: key=value"):
        benchmark.parse_assignments(["novalue"])


def finished_cell(tmp_path, total_steps=3000):
    """A cell whose run directory looks like a finished 3-epoch run (config, marker), without training."""
    grid = Grid(["ppo"], [TASK], [0], total_steps=total_steps, settings={"steps_per_epoch": 1000})
    cell = plan_cells(grid, tmp_path)[0]
    run_dir = Path(cell.run_dir)
    run_dir.mkdir(parents=True)
    save_run_config(run_dir / "config.json", *benchmark.build_configs(cell))
    return cell, run_dir


def test_finished_run_is_done_and_a_longer_budget_resumes_it(tmp_path):
    cell, run_dir = finished_cell(tmp_path)
    assert cell_state(cell) == "pending"  # started, never finished
    (run_dir / "DONE.json").write_text(json.dumps({"epochs": 3}))
    assert cell_state(cell) == "done"
    longer = plan_cells(Grid(["ppo"], [TASK], [0], total_steps=5000, settings={"steps_per_epoch": 1000}),
                        tmp_path)[0]
    assert cell_state(longer) == "pending" and not (run_dir / "DONE.json").exists()


def test_final_checkpoint_without_marker_counts_as_done(tmp_path):
    cell, run_dir = finished_cell(tmp_path)
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "epoch_000002.pt").write_bytes(b"")
    assert cell_state(cell) == "pending"
    (run_dir / "checkpoints" / "epoch_000003.pt").write_bytes(b"")
    assert cell_state(cell) == "done" and json.loads((run_dir / "DONE.json").read_text())["epochs"] == 3


def test_a_directory_holding_another_run_is_refused(tmp_path):
    cell, run_dir = finished_cell(tmp_path)
    (run_dir / "DONE.json").write_text(json.dumps({"epochs": 3}))
    other = plan_cells(Grid(["ppo"], [TASK], [0], total_steps=3000,
                            settings={"steps_per_epoch": 1000, "update_iters": 7}), tmp_path)[0]
    with pytest.raises(BadInputError, match=r"other settings \(algo_config.update_iters\)"):
        cell_state(other)
    shorter = plan_cells(Grid(["ppo"], [TASK], [0], total_steps=1000, settings={"steps_per_epoch": 1000}),
                         tmp_path)[0]
    with pytest.raises(BadInputError, match="more than the 1 asked for"):
        cell_state(shorter)


CRASHY = '''
import os
from pathlib import Path

from cmdp.benchmark import CellResult
from cmdp.run_files import STARTED_FILE


def run(cell, token):
    run_dir = Path(cell.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / STARTED_FILE).write_text(token)
    if cell.seed == 1:
        os._exit(3)  # a crash: no exception, the worker process is gone
    return CellResult(cell.name, "done", 0.5)
'''


def test_a_worker_that_dies_fails_its_cell_only(tmp_path, monkeypatch):
    (tmp_path / "crashy_cells.py").write_text(textwrap.dedent(CRASHY))
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers get this sys.path
    import crashy_cells

    cells = plan_cells(Grid(["ppo"], [TASK], [0, 1, 2]), tmp_path / "grid")
    seen = []
    results = benchmark.run_local(cells, 1, lambda cell, result: seen.append(result.name), crashy_cells.run)
    status = {r.name: r.status for r in results}
    assert status == {cells[0].name: "done", cells[1].name: "failed", cells[2].name: "done"}
    assert "worker process died" in results[1].error
    assert "died 2 times" in (Path(cells[1].run_dir) / "error.txt").read_text()
    assert sorted(seen) == sorted(c.name for c in cells)


class FakeRef:
    def __init__(self, value):
        self.value = value


class FakeRay(types.ModuleType):
    """Just enough of ray for run_ray: a task runs when submitted; records the options and the most tasks
    in flight at once."""

    def __init__(self):
        super().__init__("ray")
        self.options, self.in_flight, self.most_in_flight = {}, 0, 0

    def is_initialized(self):
        return False

    def init(self, address=None):
        self.address = address

    def remote(self, **options):
        self.options = options

        def wrap(fn):
            outer = self

            class Remote:
                def remote(self, *args):
                    outer.in_flight += 1
                    outer.most_in_flight = max(outer.most_in_flight, outer.in_flight)
                    return FakeRef(fn(*args))

            return Remote()

        return wrap

    def wait(self, refs, num_returns=1):
        return refs[:num_returns], refs[num_returns:]

    def get(self, ref):
        self.in_flight -= 1
        if isinstance(ref.value, Exception):
            raise ref.value
        return ref.value


def test_ray_backend_runs_the_same_function(tmp_path, monkeypatch):
    fake = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    cells = plan_cells(Grid(["ppo"], [TASK], [0, 1, 2]), tmp_path)

    def run(cell, token):
        return RuntimeError("node lost") if cell.seed == 2 else CellResult(cell.name, "done", 1.0)

    results = benchmark.run_ray(cells, 2, lambda cell, result: None, run)
    assert [r.status for r in results] == ["done", "done", "failed"]
    assert "node lost" in results[2].error
    assert fake.options["num_cpus"] == 1 and fake.most_in_flight <= 2


def test_ray_backend_without_ray_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    cells = plan_cells(Grid(["ppo"], [TASK], [0]), tmp_path)
    with pytest.raises(BadInputError, match=r"pip install 'cmdp\[ray\]'"):
        benchmark.run_ray(cells, None, lambda cell, result: None)


@pytest.mark.parametrize("args, message", [
    (["--algos", "nope", "--tasks", TASK], "unknown algorithm 'nope'"),
    (["--algos", "ppo"], "no tasks given"),
    (["--algos", "ppo", "--tasks", TASK, "--set", "bogus=1"], "unknown setting in --set 'bogus'"),
    (["--algos", "ppo", "--tasks", TASK, "--backend", "slurm"], "unknown backend 'slurm'; valid: local, ray"),
    (["--algos", "ppo", "--tasks", TASK, "--workers", "0"], "bad value for --workers"),
    (["--grid", "missing.toml"], "does not exist"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, args, message):
    assert main(["benchmark", *args, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
