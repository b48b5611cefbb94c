"""dex train / evaluate / report / show-episode on tiny runs (horizon 20, a few hundred steps)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from stages.cli import app
from stages.core.artifacts import read_artifact
from stages.grasping.hand_map import HandType

runner = CliRunner()
TINY = ["--horizon", "20", "--n-envs", "2", "--n-steps", "100", "--batch-size", "100",
        "--eval-every", "200", "--checkpoint-every", "200", "--eval-episodes", "1",
        "--eval-workers", "1"]


@pytest.fixture(scope="module")
def inits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Grasp priors planned on the ground-truth mask: 4 train placements, 12 test (one each)."""
    from stages.plan_inits import PlanInitsConfig
    from stages.plan_inits import run as plan

    root = tmp_path_factory.mktemp("rl-inits")
    cache = tmp_path_factory.getbasetemp() / "dex-cache"
    out = {"train": root / "train.zarr", "test": root / "test.zarr"}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEX_CACHE", str(cache))
        plan(PlanInitsConfig(out=out["train"], task="laptop", split="train", n=4, oracle_seg=True))
        plan(PlanInitsConfig(out=out["test"], task="laptop", split="test", n=12, oracle_seg=True))
    return out


def _train(inits, out: Path, *extra: str):
    return runner.invoke(app, ["train", "--task", "laptop", "--init", "grasp", "--inits",
                               str(inits["train"]), "--test-inits", str(inits["test"]),
                               "--out", str(out), *TINY, *extra])


@pytest.fixture(scope="module")
def tiny_run(inits, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "laptop-grasp-0.zarr"
    result = _train(inits, out, "--steps", "400")
    assert result.exit_code == 0, result.output
    return out


def test_train_writes_weights_curve_and_config_that_read_back_without_pickle(tiny_run, inits):
    from stages.rl.policy import inference_policy
    from stages.rl.runs import checkpoint_path, read_run
    from stages.sim.tasks import ENV_IDS  # noqa: F401

    state, art = read_run(tiny_run)
    assert state.meta["complete"] and state.meta["steps"] == 400
    assert [p["step"] for p in state.curve] == [0, 200, 400]
    for p in state.curve:
        assert 0.0 <= p["success"] <= 1.0 and 0.0 <= p["progress"] <= 1.0 and p["length"] == 20
    assert state.curve[1]["train_episodes"] == 10  # 200 steps of 20-step episodes
    assert state.meta["settings"]["horizon"] == 20 and state.meta["init_mode"] == "grasp"
    assert {i["schema"] for i in art.header["inputs"]} == {"dex.inits"}
    assert len(art.header["provenance"]["curve"]["wall_s"]) == 3
    assert not checkpoint_path(tiny_run).exists()
    # The stored arrays are the policy: a fresh one loads them and acts.
    import gymnasium

    from stages.sim.tasks import ENV_IDS as ids

    env = gymnasium.make(ids["laptop"], split="test", init_mode="fixed", horizon=20).unwrapped
    policy = inference_policy(env.observation_space, env.action_space, state.policy)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)
    assert action.shape == (22,) and np.all(np.isfinite(action))
    env.close()
    # Nothing in the artifact is a pickle: every stored file is zarr JSON or a chunk.
    assert not any(p.suffix in (".pkl", ".pt", ".zip") for p in tiny_run.rglob("*"))


def test_resume_continues_the_step_count_and_the_curve(tiny_run, inits, tmp_path):
    import shutil

    from stages.rl.runs import read_run

    out = tmp_path / "run.zarr"
    shutil.copytree(tiny_run, out)
    result = _train(inits, out, "--steps", "600", "--resume")
    assert result.exit_code == 0, result.output
    state, _ = read_run(out)
    before, _ = read_run(tiny_run)
    assert state.meta["steps"] == 600
    assert [p["step"] for p in state.curve] == [0, 200, 400, 600]
    for got, was in zip(state.curve[:3], before.curve, strict=True):  # the earlier points kept
        assert got.keys() == was.keys()
        np.testing.assert_array_equal(list(got.values()), list(was.values()))
    # Adam's state round-trips: the same arrays, each of the same shape, steps counted on.
    assert state.optimizer.keys() == before.optimizer.keys()
    for name, value in state.optimizer.items():
        assert value.shape == before.optimizer[name].shape, name
    steps = [n for n in state.optimizer if n.endswith("/step")]
    assert steps and all(state.optimizer[n] > before.optimizer[n] for n in steps)


def test_kill_9_then_resume_gives_an_unbroken_curve(inits, tmp_path):
    from stages.rl.runs import checkpoint_path, read_run

    out = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "stages.cli", "train", "--task", "laptop", "--init", "grasp",
           "--inits", str(inits["train"]), "--test-inits", str(inits["test"]), "--out", str(out),
           "--steps", "800", *TINY]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True, env={**os.environ})
    ckpt = checkpoint_path(out)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists():
            state, _ = read_run(ckpt)
            if state.steps >= 200:
                break
        time.sleep(0.5)
    assert proc.poll() is None, "training ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists() and ckpt.exists()
    killed_at = read_run(ckpt)[0].steps
    result = runner.invoke(app, cmd[3:] + ["--resume"])
    assert result.exit_code == 0, result.output
    state, _ = read_run(out)
    steps = [p["step"] for p in state.curve]
    assert state.meta["steps"] == 800 and steps == list(range(0, 801, 200)), (killed_at, steps)


def test_an_env_worker_that_dies_stops_training_with_one_line_not_a_hang(inits, tmp_path):
    """A worker process that raises (here: train inits whose row 1 was planned for another
    placement) ends dex train with a one-line error and status 13. SB3's own close after a
    failed step waits for replies already read and hung a run for good."""
    from stages.core.artifacts import read_artifact
    from stages.rl.runs import checkpoint_path
    from stages.sim.tasks.inits import INIT_ARRAYS, write_inits_rows

    art = read_artifact(inits["train"], "dex.inits")
    rows = {name: art.load(name) for name in INIT_ARRAYS}
    assert rows["valid"].all() and len(rows["valid"]) == 4
    rows["object_xyz"] = rows["object_xyz"].copy()
    rows["object_xyz"][1, 0] += 0.05  # not where the env re-places it: reset raises
    bad = write_inits_rows(tmp_path / "moved.zarr", rows, stage="test", config={}, meta=dict(art.meta))
    out = tmp_path / "run.zarr"
    cmd = [sys.executable, "-m", "stages.cli", "train", "--task", "laptop", "--init", "grasp",
           "--inits", str(bad.path), "--test-inits", str(inits["test"]), "--out", str(out),
           "--steps", "2000", *TINY]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env={**os.environ})
    last = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 13, done.stderr[-2000:]
    assert "env worker process died" in last, last
    # it died before the first checkpoint (every 200 steps): none is claimed
    assert "no checkpoint was written yet" in last and not checkpoint_path(out).exists(), last
    assert not out.exists()


def test_evaluate_is_deterministic_and_the_same_for_any_worker_count(tiny_run, inits, tmp_path):
    """The same command twice, 1 or 2 workers, and two --shard halves --merge'd: one content
    hash (the second run of the same seed is the sharded one)."""
    outs = []
    for name, workers in (("a", 1), ("c", 2)):
        out = tmp_path / f"{name}.zarr"
        result = runner.invoke(app, ["evaluate", str(tiny_run), "--episodes-per-object", "1",
                                     "--workers", str(workers), "--out", str(out)])
        assert result.exit_code == 0, result.output
        outs.append(read_artifact(out, "dex.eval"))
    # Each episode records its start's hand type (the test inits' row), and meta splits by it.
    plan = read_artifact(inits["test"], "dex.inits")
    planned_type = {(int(i), int(s)): int(t) if v else -1 for i, s, t, v in zip(
        plan.load("instance"), plan.load("seed"), plan.load("hand_type"), plan.load("valid"), strict=True)}
    ev = outs[0]
    types = ev.load("hand_type")
    assert types.tolist() == [planned_type[(int(i), int(s))] for i, s in
                              zip(ev.load("instance"), ev.load("placement_seed"), strict=True)]
    per_type = ev.meta["per_hand_type_success"]
    assert sum(v["episodes"] for v in per_type.values()) == int((types >= 0).sum()) > 0
    for name, v in per_type.items():
        chosen = types == HandType[name.upper()]
        assert v["success"] == pytest.approx(float(ev.load("success")[chosen].mean()))
    for i in (1, 0):  # any order
        result = runner.invoke(app, ["evaluate", str(tiny_run), "--episodes-per-object", "1",
                                     "--workers", "1", "--shard", f"{i}/2",
                                     "--out", str(tmp_path / f"half{i}.zarr")])
        assert result.exit_code == 0, result.output
        if i == 1:
            assert "episodes 6..11 of 12" in result.output
    half = read_artifact(tmp_path / "half0.zarr", "dex.eval")
    assert half.meta["episode_range"] == [0, 6] and len(half.load("success")) == 6
    result = runner.invoke(app, ["evaluate", "--merge", str(tmp_path / "half1.zarr"),
                                 str(tmp_path / "half0.zarr"), "--out", str(tmp_path / "b.zarr")])
    assert result.exit_code == 0, result.output
    outs.insert(1, read_artifact(tmp_path / "b.zarr", "dex.eval"))
    # one half twice is not the whole: a one-line error naming the gap
    result = runner.invoke(app, ["evaluate", "--merge", str(tmp_path / "half0.zarr"),
                                 str(tmp_path / "half0.zarr"), "--out", str(tmp_path / "x.zarr")])
    assert result.exit_code == 8 and len(result.output.strip().splitlines()) == 1, result.output
    assert not (tmp_path / "x.zarr").exists()
    # dex report finds the run of a merged evaluation, and refuses a shard
    result = runner.invoke(app, ["report", str(tiny_run), str(tmp_path / "b.zarr"),
                                 "--out", str(tmp_path / "rep")])
    assert result.exit_code == 0, result.output
    row = next(r for r in (tmp_path / "rep" / "report.md").read_text().splitlines()
               if r.startswith("| laptop | grasp"))
    assert row.split("|")[9].strip() != "–", row  # the "dex evaluate %" column
    result = runner.invoke(app, ["report", str(tiny_run), str(tmp_path / "half0.zarr"),
                                 "--out", str(tmp_path / "rep2")])
    assert result.exit_code == 8 and "--merge" in result.output, result.output
    a, b, c = outs
    assert a.header["content_hash"] == b.header["content_hash"] == c.header["content_hash"]
    assert len(a.load("success")) == 12 and sorted(set(a.load("instance").tolist())) == list(range(12))
    assert np.all(a.load("length") == 20)
    assert set(a.meta["per_object_success"]) == {str(i) for i in range(12)}
    # The curve's last point ran the same episodes with the same weights (seed 0).
    from stages.rl.runs import read_run

    state, _ = read_run(tiny_run)
    assert a.meta["success"] == pytest.approx(state.curve[-1]["success"])
    assert float(a.load("progress").mean()) == pytest.approx(state.curve[-1]["progress"])


def test_a_runs_test_inits_are_found_by_content_hash_after_a_move(tiny_run, inits, tmp_path):
    """dex evaluate without --test-inits takes the inits the run recorded: at their path while
    the content there is theirs, else the artifact with their hash near the run (both moved to
    results/choices/), and never other inits planned at the old path since."""
    import shutil

    import zarr

    from stages.rl.runs import run_test_inits

    assert run_test_inits(read_artifact(tiny_run, "dex.run")) == inits["test"]
    results = tmp_path / "results"
    run = results / "laptop" / "runs" / "grasp-0.zarr"
    shutil.copytree(tiny_run, run)
    old = results / "laptop" / "inits-test.zarr"  # where the run's header now says they are
    header = dict(zarr.open_group(run, mode="r").attrs["dex"])
    header["config"] = {**header["config"], "test_inits": str(old)}
    header["inputs"] = [{**i, "path": str(old)} if i["path"] == str(inits["test"]) else i
                        for i in header["inputs"]]
    zarr.open_group(run, mode="r+").attrs["dex"] = header
    assert run_test_inits(read_artifact(run, "dex.run")) is None  # nothing there yet
    shutil.copytree(inits["train"], old)  # other inits planned at the old path since
    moved = results / "choices" / "laptop-inits-test.zarr"
    shutil.copytree(inits["test"], moved)
    assert run_test_inits(read_artifact(run, "dex.run")) == moved
    out = tmp_path / "e.zarr"
    result = runner.invoke(app, ["evaluate", str(run), "--episodes-per-object", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    evaluation = read_artifact(out, "dex.eval")
    assert evaluation.load("success").shape == (12,)
    used = [i for i in evaluation.header["inputs"] if i["schema"] == "dex.inits"]
    assert [Path(i["path"]) for i in used] == [moved], used
    # From inside the run's folder (a relative run path) the search still goes up.
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(run.parent)
        assert run_test_inits(read_artifact(Path(run.name), "dex.run")) == moved
    shutil.rmtree(moved)
    result = runner.invoke(app, ["evaluate", str(run), "--out", str(tmp_path / "f.zarr")])
    assert result.exit_code == 8 and "pass --test-inits" in result.output, result.output
    # A fixed start's episodes are its test inits' placements too: with those inits gone it is
    # the same error, not other (seed-numbered) placements.
    group = zarr.open_group(run, mode="r+")
    group.attrs["meta"] = {**group.attrs["meta"], "init_mode": "fixed"}
    result = runner.invoke(app, ["evaluate", str(run), "--out", str(tmp_path / "g.zarr")])
    assert result.exit_code == 8 and "pass --test-inits" in result.output, result.output
    assert not (tmp_path / "g.zarr").exists()


def test_report_draws_the_curves_and_the_table(tiny_run, tmp_path):
    from PIL import Image

    result = runner.invoke(app, ["report", str(tiny_run), "--out", str(tmp_path / "rep")])
    assert result.exit_code == 0, result.output
    png, md = tmp_path / "rep" / "curves.png", tmp_path / "rep" / "report.md"
    with Image.open(png) as im:
        assert im.size[0] >= 300 and im.size[1] >= 200
        assert len(set(np.asarray(im.convert("L")).ravel().tolist())) > 10  # something drawn
    text = md.read_text()
    assert "| laptop | grasp | 1 |" in text and "90.0" in text  # our row beside the paper's


def test_report_gives_each_cell_over_its_seeds_as_mean_and_std():
    from stages.report import _Run, _table, _totals

    runs = [_Run(Path(f"grasp-{seed}.zarr"), "toilet", "grasp", seed, np.array([0, 100_000]),
                 np.array([0.0, curve]), 1600.0, 90.0, True, evaluation=evaluated)
            for seed, (curve, evaluated) in enumerate([(0.625, 0.683), (0.375, 0.433)])]
    runs.append(_Run(Path("fixed-0.zarr"), "toilet", "fixed", 0, np.array([0, 100_000]),
                     np.array([0.0, 0.0]), 1100.0, 120.0, True, evaluation=0.0))
    rows = {r.split("|")[2].strip(): r.split("|") for r in _table(runs).splitlines()[2:]}
    assert rows["grasp"][3].strip() == "2" and rows["fixed"][3].strip() == "1"
    assert rows["grasp"][5].strip() == "50.0 ± 12.5"  # the curve's last point over seeds
    assert rows["fixed"][5].strip() == "0.0"  # one seed: the value alone, as dex evaluate's
    assert rows["grasp"][6].strip() == "50.0 ± 12.5 at 0.10 M"  # at the paper's point
    assert rows["grasp"][9].strip() == "55.8 ± 12.5"  # dex evaluate over seeds
    assert rows["fixed"][9].strip() == "0.0"  # one seed: the value alone
    assert rows["grasp"][10].strip() == "–"  # no 16x evaluation given
    # what the runs cost: 3 runs x 100 k steps, 1600 + 1600 + 1100 s
    assert _totals(runs).startswith("3 runs, 0.30 M env steps, 1.2 h of training wall time")
    # a run continued to 200 k by another (dex train --resume on a copy): its 100 k steps and
    # time are the longer run's first ones, counted once
    longer = _Run(Path("grasp-0-200k.zarr"), "toilet", "grasp", 0, np.array([0, 100_000, 200_000]),
                  np.array([0.0, 0.625, 0.7]), 3000.0, 90.0, True)
    assert _totals([*runs, longer]).startswith(
        "4 runs, 0.40 M env steps, 1.6 h of training wall time summed over the runs (1 of them continued")


def test_report_keeps_runs_from_different_priors_in_different_cells():
    from stages.report import _Run, _table, _with_variants

    def run(seed, mode, prior):
        return _Run(Path(f"{mode}-{seed}.zarr"), "faucet", mode, seed, np.array([0, 400_000]),
                    np.array([0.0, 0.1 * (seed + 1)]), 4000.0, 110.0, True,
                    settings={"log_std_init": -1.0}, prior=prior)

    runs = _with_variants([run(0, "grasp", "sha256:aaaa11112222333344"), run(1, "grasp", "sha256:bbbb"),
                           run(2, "grasp", "sha256:bbbb"), run(0, "fixed", None)])
    assert [r.variant for r in runs] == ["", "prior=aaaa11112222", "prior=bbbb", "prior=bbbb"]
    rows = [r.split("|") for r in _table(runs).splitlines()[2:]]
    assert [(r[2].strip(), r[3].strip()) for r in rows] == [
        ("fixed", "1"), ("grasp [prior=aaaa11112222]", "1"), ("grasp [prior=bbbb]", "2")]
    # one prior among the runs: no label, one cell
    same = _with_variants([run(0, "grasp", "sha256:bbbb"), run(1, "grasp", "sha256:bbbb")])
    assert [r.variant for r in same] == ["", ""]
    # a run continued to a longer budget is its own cell, not a seed of the shorter one's
    longer = run(2, "grasp", "sha256:bbbb")
    longer.steps = np.array([0, 400_000, 800_000])
    longer.success = np.array([0.0, 0.3, 0.5])
    budgets = _with_variants([run(0, "grasp", "sha256:bbbb"), run(1, "grasp", "sha256:bbbb"), longer])
    assert [r.variant for r in budgets] == ["steps=400k", "steps=400k", "steps=800k"]
    rows = [r.split("|") for r in _table(budgets).splitlines()[2:]]
    assert [(r[2].strip(), r[3].strip(), r[4].strip(), r[5].strip()) for r in rows] == [
        ("grasp [steps=400k]", "2", "400 k", "15.0 ± 5.0"), ("grasp [steps=800k]", "1", "800 k", "50.0")]


def test_show_episode_writes_a_gif_of_the_episode(tiny_run, tmp_path):
    from PIL import Image

    out = tmp_path / "ep.gif"
    result = runner.invoke(app, ["show-episode", str(tiny_run), "--instance", "3", "--every", "5",
                                 "--size", "96", "--out", str(out)])
    assert result.exit_code == 0, result.output
    with Image.open(out) as im:
        assert im.n_frames == 5  # steps 0, 5, 10, 15, 20
        assert im.size == (128, 96)
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    assert np.abs(frames[-1] - frames[0]).mean() > 0.5  # the scene changed


@pytest.mark.parametrize("flag,value", [("--lr", "nan"), ("--lr", "inf"), ("--gamma", "-inf"),
                                        ("--clip-range", "nan"), ("--hand-action-scale", "nan"),
                                        ("--max-minutes", "nan"), ("--log-std-init", "inf")])
def test_non_finite_options_are_one_line_errors(flag, value, tmp_path):
    result = runner.invoke(app, ["train", "--task", "laptop", "--init", "fixed", "--out",
                                 str(tmp_path / "x.zarr"), flag, value])
    assert result.exit_code == 8, result.output
    assert len(result.output.strip().splitlines()) == 1 and "finite" in result.output


def test_bad_inputs_are_one_line_errors(tmp_path, tiny_run):
    cases = [
        (["train", "--task", "laptop", "--init", "grasp", "--out", str(tmp_path / "x.zarr")], 8),
        (["train", "--task", "laptp", "--init", "fixed", "--out", str(tmp_path / "x.zarr")], 9),
        (["train", "--task", "laptop", "--init", "fixed", "--out", str(tiny_run)], 12),
        (["train", "--task", "laptop", "--init", "fixed", "--n-steps", "333", "--out",
          str(tmp_path / "x.zarr")], 8),
        (["evaluate", str(tmp_path / "none.zarr"), "--out", str(tmp_path / "e.zarr")], 3),
        (["evaluate", str(tiny_run), "--episodes-per-object", "5", "--out", str(tmp_path / "e.zarr")], 8),
        (["evaluate", "--out", str(tmp_path / "e.zarr")], 8),
        (["evaluate", str(tiny_run), "--shard", "2/2", "--out", str(tmp_path / "e.zarr")], 8),
        (["evaluate", "--merge", str(tmp_path / "none.zarr"), "--out", str(tmp_path / "e.zarr")], 3),
        (["evaluate", str(tiny_run), str(tiny_run), "--out", str(tmp_path / "e.zarr")], 8),
        # The run's own test inits hold test objects in the normal workspace: another split or
        # workspace needs its own, not those paired with other objects or placements.
        (["evaluate", str(tiny_run), "--split", "train", "--out", str(tmp_path / "e.zarr")], 8),
        (["evaluate", str(tiny_run), "--workspace", "big", "--out", str(tmp_path / "e.zarr")], 8),
        (["show-episode", str(tiny_run), "--split", "train", "--out", str(tmp_path / "e.gif")], 8),
        (["show-episode", str(tiny_run), "--workspace", "big", "--out", str(tmp_path / "e.gif")], 8),
    ]
    for args, code in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == code, (args, result.output)
        assert len(result.output.strip().splitlines()) == 1, result.output


def test_ppo_updates_fit_the_value_and_favour_advantageous_actions(inits):
    """A test of learning that can fail: PPO's own update on one real rollout lowers the value
    loss on it and raises the likelihood of the actions with above-median advantage."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs, make_env
    from stages.rl.trainer import build_ppo

    torch.manual_seed(0)
    s = RLSettings(n_envs=1, n_steps=200, batch_size=50, n_epochs=10, horizon=20, lr=1e-3)
    kwargs = env_kwargs("laptop", "train", "grasp", inits["train"], s.env_options())
    venv = DummyVecEnv([lambda: make_env("laptop", kwargs)])
    model = build_ppo(venv, s, None, seed=0)
    _, cb = model._setup_learn(200, None)  # what learn() does first: buffers, env reset
    model.collect_rollouts(venv, cb, model.rollout_buffer, n_rollout_steps=200)
    batch = next(model.rollout_buffer.get(batch_size=200))
    adv = batch.advantages
    positive = adv > adv.median()  # the better half of the actions taken

    def measure() -> tuple[float, float]:
        with torch.no_grad():
            values, log_prob, _ = model.policy.evaluate_actions(batch.observations, batch.actions)
        value_loss = torch.mean((batch.returns - values.flatten()) ** 2).item()
        return value_loss, (log_prob[positive] - batch.old_log_prob[positive]).mean().item()

    loss0, ratio0 = measure()
    model.train()
    loss1, ratio1 = measure()
    venv.close()
    assert abs(ratio0) < 1e-4  # before the update, the policy is the one that acted
    assert loss1 < 0.7 * loss0, (loss0, loss1)
    assert ratio1 > 0.0, ratio1  # advantageous actions became more likely


def test_tensorboard_without_the_extra_is_a_one_line_error(tmp_path):
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("tensorboard is installed: the missing-extra error cannot be shown")
    result = runner.invoke(app, ["train", "--task", "laptop", "--init", "fixed", "--out",
                                 str(tmp_path / "x.zarr"), "--tensorboard", str(tmp_path / "tb")])
    assert result.exit_code == 8 and "pip install -e '.[tensorboard]'" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_max_minutes_stops_at_a_checkpoint_and_resume_refuses_other_settings(inits, tmp_path):
    from stages.rl.runs import checkpoint_path, read_run

    out = tmp_path / "stopped.zarr"
    result = _train(inits, out, "--steps", "600", "--max-minutes", "0.001")
    assert result.exit_code == 0, result.output
    assert not out.exists() and "stopped; --resume continues" in result.output
    state, _ = read_run(checkpoint_path(out))
    assert state.steps == 0 and not state.meta["complete"]
    assert [p["step"] for p in state.curve] == [0]  # no extra step and no extra point
    # A plain rerun would throw the checkpoint away: it is refused.
    result = _train(inits, out, "--steps", "600")
    assert result.exit_code == 12 and "--resume" in result.output
    # Resuming with another init mode or reward is refused with one line, naming what differs;
    # a setting added after the run was stored (here lr_schedule) reads as it trained, not as
    # a difference.
    import zarr

    group = zarr.open_group(checkpoint_path(out), mode="r+")
    meta = dict(group.attrs["meta"])
    meta["settings"] = {k: v for k, v in meta["settings"].items() if k != "lr_schedule"}
    group.attrs["meta"] = meta
    result = _train(inits, out, "--steps", "600", "--resume", "--finger-target", "goal_point")
    assert result.exit_code == 8 and "finger_target" in result.output, result.output
    assert "lr_schedule" not in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1


def test_settings_of_a_run_stored_before_a_setting_existed_read_as_it_trained():
    """A run's stored settings lack the fields added after it: they read as what it trained
    with (no grasp or palm bonus, progress always paid, a constant learning rate), not as
    today's defaults; an unknown schedule is refused by name."""
    from stages.core.errors import UnknownNameError
    from stages.rl.config import RLSettings

    now = RLSettings()
    old = {k: v for k, v in now.to_dict().items()
           if k not in ("grasp_bonus", "grasp_bonus_scale", "palm_weight", "palm_bonus", "progress_gate",
                        "progress_gate_floor", "palm_frame", "palm_lambda", "lr_schedule")}
    read = RLSettings.from_dict(old)
    assert (read.grasp_bonus, read.grasp_bonus_scale, read.palm_weight, read.palm_bonus,
            read.progress_gate, read.palm_frame) == (0.0, "flat", 1.0, 0.0, "none", "part")
    assert read.lr_schedule == "constant"
    with pytest.raises(UnknownNameError, match="lr schedule 'cosine'; expected one of constant, linear"):
        RLSettings(lr_schedule="cosine")
    assert RLSettings.from_dict(now.to_dict()) == now
    reward = read.env_options()["reward"]
    assert (reward.palm_bonus, reward.progress_gate, reward.palm_frame) == (0.0, "none", "part")
    assert read.progress_gate_floor == reward.progress_gate_floor == 0.0
    assert reward.palm_lambda == reward.finger_lambda == -0.03
    assert now.env_options()["reward"].palm_bonus == now.palm_bonus


def test_linear_lr_schedule_anneals_each_update_to_zero_at_the_last_step(inits):
    """--lr-schedule linear: the rate of each PPO update is lr times the share of the run's
    steps left after its rollout (SB3's LinearSchedule); constant keeps lr."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs, make_env
    from stages.rl.trainer import build_ppo

    class Rates(BaseCallback):
        def _on_rollout_start(self) -> None:  # the rate the previous update used
            self.rates.append(self.model.policy.optimizer.param_groups[0]["lr"])

        def _on_step(self) -> bool:
            return True

    got = {}
    for schedule in ("constant", "linear"):
        s = RLSettings(n_envs=1, n_steps=100, batch_size=100, n_epochs=1, horizon=20, lr=1e-3,
                       lr_schedule=schedule)
        kwargs = env_kwargs("laptop", "train", "grasp", inits["train"], s.env_options())
        venv = DummyVecEnv([lambda kwargs=kwargs: make_env("laptop", kwargs)])
        model = build_ppo(venv, s, None, seed=0)
        cb = Rates()
        cb.rates = []
        model.learn(300, callback=cb)
        got[schedule] = cb.rates[1:] + [model.policy.optimizer.param_groups[0]["lr"]]
        venv.close()
    assert got["constant"] == pytest.approx([1e-3] * 3)
    assert got["linear"] == pytest.approx([2e-3 / 3, 1e-3 / 3, 0.0])
