"""Stable-Baselines3 agents in ``certify`` / ``evaluate`` (``riskrl.worlds.sb3``) and the SB3 VecEnv
adapter of the native vector envs (``riskrl.gym.sb3``).

The tests marked ``sb3`` need the sb3 extra (``make test-sb3``); the default suite skips them. The
unmarked ones run in the default suite: the one-line error without the extra (simulated where
the extra is installed) and the parsing that needs no model.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riskrl.base.errors import BadInput
from riskrl.worlds.sb3 import EXTRA, SB3Spec, algorithms_of, parse_spec
from tests.conftest import ROOT
from tests.faults.helpers import inproc

PAPER = ROOT / "experiments" / "paper-grid.yaml"  # the world of riskrl/PaperGrid-v0
GRID_ID = "riskrl/PaperGrid-v0"


def errors(res) -> list[str]:
    return [line for line in res.stderr.splitlines() if line.startswith("riskrl: error:")]


# --------------------------------------------------------------------------------------------
# Default suite: no sb3 needed


@pytest.mark.parametrize("command", ["certify-gym", "certify-world", "evaluate"])
def test_without_the_extra_an_sb3_policy_is_one_line_exit_2(tmp_path, monkeypatch, command):
    """Without stable_baselines3 (None in sys.modules: its import fails as when it is not
    installed) every command that reads ``sb3:`` says which extra to install; nothing written."""
    pytest.importorskip("gymnasium")
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    policy, out = "sb3:model.zip", tmp_path / "out"
    args = {
        "certify-gym": ["certify", f"gym:{GRID_ID}", policy, "--delta", "0.1"],
        "certify-world": ["certify", PAPER, policy, "--delta", "0.1"],
        "evaluate": ["evaluate", PAPER, policy],
    }[command]
    res = inproc(*args, "--out", out)
    assert res.returncode == 2, res.stderr
    assert errors(res) == [f"riskrl: error: {policy}: {EXTRA}"], res.stderr
    assert EXTRA == "needs the sb3 extra: pip install 'riskrl[sb3]'"
    assert "Traceback" not in res.stderr and not out.exists()


def test_the_policy_spec_is_parsed_and_an_existing_path_is_taken_whole(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert parse_spec("sb3:m.zip") == SB3Spec(Path("m.zip"))
    assert parse_spec("sb3:PPO:m.zip") == SB3Spec(Path("m.zip"), "PPO")
    assert parse_spec("sb3:dqn:stochastic:m.zip") == SB3Spec(Path("m.zip"), "DQN", True)
    assert parse_spec("sb3:stochastic:A2C:d/m.zip") == SB3Spec(Path("d/m.zip"), "A2C", True)
    assert parse_spec("sb3:PPO2:m.zip") == SB3Spec(Path("PPO2:m.zip"))  # not an algorithm: a path
    (tmp_path / "PPO:odd.zip").write_bytes(b"")
    assert parse_spec("sb3:PPO:odd.zip") == SB3Spec(Path("PPO:odd.zip"))
    assert SB3Spec(Path("m.zip"), "DQN", True).text() == f"sb3:DQN:stochastic:{tmp_path / 'm.zip'}"
    with pytest.raises(BadInput, match="give the model's zip"):
        parse_spec("sb3:PPO:")


def _data(module: str, *keys: str) -> dict:
    """A zip's data JSON as SB3 writes it (the policy class pickled, its module beside)."""
    return {"policy_class": {":type:": "<class 'abc.ABCMeta'>", "__module__": module}} | dict.fromkeys(
        keys, 1
    )


def test_the_algorithm_is_inferred_from_the_policy_module_and_the_keys():
    """The keys each class records (read from SB3 2.9's zips: PPO alone of the actor-critic
    family has n_epochs and clip_range; TD3 and DDPG save the same)."""
    common = "stable_baselines3.common.policies"
    assert algorithms_of(_data(common, "n_epochs", "clip_range", "gae_lambda")) == ["PPO"]
    assert algorithms_of(_data(common, "gae_lambda")) == ["A2C"]
    assert algorithms_of(_data("stable_baselines3.dqn.policies", "exploration_rate")) == ["DQN"]
    assert algorithms_of(_data("stable_baselines3.sac.policies")) == ["SAC"]
    assert algorithms_of(_data("stable_baselines3.td3.policies", "policy_delay")) == ["TD3", "DDPG"]
    assert algorithms_of(_data("my_package.policies")) == []
    assert algorithms_of({"n_epochs": 3}) == []


# --------------------------------------------------------------------------------------------
# With the sb3 extra


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A PPO and a DQN trained briefly on riskrl/PaperGrid-v0 (eta 50), through the SB3 VecEnv
    adapter (4 copies, seed 0), saved; a few seconds each on one torch thread."""
    sb3 = pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from stable_baselines3.common.vec_env import VecMonitor

    from riskrl.gym.sb3 import make_vec_env

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("sb3")
    out = {}
    for name, make in (
        ("PPO", lambda env: sb3.PPO("MlpPolicy", env, n_steps=128, batch_size=128, n_epochs=4, seed=0,
                                    device="cpu")),
        ("DQN", lambda env: sb3.DQN("MlpPolicy", env, learning_starts=200, seed=0, device="cpu")),
    ):  # fmt: skip
        env = VecMonitor(make_vec_env(GRID_ID, 4, seed=0, eta=50.0))
        model = make(env).learn(2048)
        assert model.num_timesteps >= 2048 and len(model.ep_info_buffer) > 0  # episodes ended, reset
        model.save(root / f"{name.lower()}.zip")
        out[name] = root / f"{name.lower()}.zip"
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _certify(*args):
    res = inproc("certify", *args)
    assert res.returncode in (0, 3), res.stderr
    return res


def _read(out: Path) -> tuple[dict, pd.DataFrame]:
    return json.loads((out / "certificate.json").read_text()), pd.read_csv(out / "episodes.csv")


COUNTS = ("verdict", "episodes", "failures", "timeouts", "episodes_run", "batches")


@pytest.mark.sb3
def test_certify_gym_an_sb3_zip_equals_its_callable_wrapper(tmp_path, models):
    """gym:riskrl/PaperGrid-v0, seed 4, 6 batches of 50 (delta 0.5, whatever the verdict): the
    zip and a module:function returning model.predict(obs, deterministic=True)[0] give the same
    episodes, row for row; the certificate records the zip's SHA-256 and the class read."""
    wrapper = tmp_path / "wrap.py"
    wrapper.write_text(
        "from stable_baselines3 import PPO\n"
        f"model = PPO.load({str(models['PPO'])!r}, device='cpu')\n"
        "def act(obs):\n    return model.predict(obs, deterministic=True)[0]\n"
    )
    common = ["--delta", "0.5", "--seed", "4", "--batch", "50", "--max-episodes", "300"]
    _certify(f"gym:{GRID_ID}", f"sb3:{models['PPO']}", *common, "--out", tmp_path / "zip")
    _certify(f"gym:{GRID_ID}", f"{wrapper}:act", *common, "--out", tmp_path / "fn")
    (cz, rz), (cf, rf) = _read(tmp_path / "zip"), _read(tmp_path / "fn")
    assert {k: cz[k] for k in COUNTS} == {k: cf[k] for k in COUNTS}
    pd.testing.assert_frame_equal(rz, rf)
    assert cz["policy"]["sha256"] == _sha256(models["PPO"]) and cz["policy"]["kind"] == "sb3"
    assert cz["policy"]["sb3"]["algorithm"] == "PPO" and "torch" in cz["policy"]["sb3"]
    assert cz["inputs"]["policy"] == f"sb3:{models['PPO'].resolve()}"
    res = inproc("certify", "--check", tmp_path / "zip" / "certificate.json")
    assert res.returncode == 0 and "reproduces" in res.stderr, res.stderr


@pytest.mark.sb3
@pytest.mark.parametrize("algo", ["PPO", "DQN"])
def test_a_riskrl_world_acts_as_the_models_policy_table(tmp_path, models, algo):
    """paper-grid.yaml (riskrl/PaperGrid-v0's world): the zip is evaluated and certified as the
    table of model.predict over the states -- the same exact values, Monte Carlo and counts as
    that table saved as .npy (seed 0, 100,000 / 8 x 100 episodes)."""
    from stable_baselines3 import DQN, PPO

    model = {"PPO": PPO, "DQN": DQN}[algo].load(models[algo], device="cpu")
    table = model.predict(np.arange(64), deterministic=True)[0].astype(np.int64)
    np.save(tmp_path / "table.npy", table)
    zip_spec = f"sb3:{algo}:{models[algo]}"
    frames = []
    for name, policy in (("zip", zip_spec), ("npy", tmp_path / "table.npy")):
        res = inproc("evaluate", PAPER, policy, "--out", tmp_path / f"e-{name}")
        assert res.returncode == 0, res.stderr
        frames.append(pd.read_csv(tmp_path / f"e-{name}" / "evaluation.csv").drop(columns="policy"))
        _certify(PAPER, policy, "--delta", "0.5", "--max-episodes", "800", "--out", tmp_path / f"c-{name}")
    pd.testing.assert_frame_equal(*frames)
    (cz, rz), (cn, rn) = _read(tmp_path / "c-zip"), _read(tmp_path / "c-npy")
    assert {k: cz[k] for k in COUNTS} == {k: cn[k] for k in COUNTS}
    pd.testing.assert_frame_equal(rz, rn)
    assert cz["policy"]["sha256"] == _sha256(models[algo]) and cz["policy"]["sb3"]["algorithm"] == algo


@pytest.mark.sb3
def test_stochastic_ppo_in_a_world_is_its_action_probabilities(tmp_path, models):
    """sb3:stochastic: in a grid world is the (S, A) table of the policy's categorical
    probabilities: exact P_fail equal to that table saved as .npy (to 1e-12), and evaluation.csv
    says stochastic."""
    import torch
    from stable_baselines3 import PPO

    model = PPO.load(models["PPO"], device="cpu")
    with torch.no_grad():
        obs = model.policy.obs_to_tensor(np.arange(64))[0]
        probs = model.policy.get_distribution(obs).distribution.probs.numpy().astype(np.float64)
    np.save(tmp_path / "p.npy", probs / probs.sum(axis=1, keepdims=True))
    rows = []
    for name, policy in (("zip", f"sb3:stochastic:{models['PPO']}"), ("npy", tmp_path / "p.npy")):
        res = inproc("evaluate", PAPER, policy, "--method", "exact", "--out", tmp_path / name)
        assert res.returncode == 0, res.stderr
        rows.append(pd.read_csv(tmp_path / name / "evaluation.csv").iloc[0])
    assert rows[0]["policy_kind"] == "stochastic"
    for col in ("p_fail_exact", "p_timeout_exact", "p_fail_exact_uncapped"):
        assert abs(rows[0][col] - rows[1][col]) < 1e-12, col


@pytest.mark.sb3
@pytest.mark.parametrize("algo", ["PPO", "DQN"])
def test_sampled_actions_follow_sb3s_probabilities_and_the_seed(models, algo):
    """At one state (DQN's exploration_rate set to 0.5 to make its epsilon visible): the
    probabilities riskrl samples from match the frequencies of SB3's own
    predict(deterministic=False) over 2,000 calls (np.random and torch seeded 0), and riskrl's
    20,000 draws (seed 7) match them, each within 5 sd + 3 / n; the same seed repeats the draws,
    another does not."""
    import torch

    from riskrl.worlds.sb3 import load

    def loaded(master: int):
        actions = load(f"sb3:stochastic:{models[algo]}", master=master)
        if algo == "DQN":
            actions.model.exploration_rate = 0.5
        return actions

    actions = loaded(7)
    state = np.full(20_000, 2 * 8 + 1, dtype=np.int64)  # (2, 1), on the West route
    probs = actions.probabilities(state[:1])[0]

    def close(drawn: np.ndarray) -> bool:
        freq = np.bincount(drawn, minlength=4) / drawn.size
        return bool(
            np.all(np.abs(freq - probs) <= 5 * np.sqrt(probs * (1 - probs) / drawn.size) + 3 / drawn.size)
        )

    np.random.seed(0)  # noqa: NPY002 (DQN's predict draws its epsilon from the legacy global)
    torch.manual_seed(0)
    actions.model.action_space.seed(0)
    theirs = np.array([actions.model.predict(state[:1], deterministic=False)[0][0] for _ in range(2000)])
    assert close(theirs), (np.bincount(theirs, minlength=4) / theirs.size, probs)
    drawn = actions(state)
    assert close(drawn), (np.bincount(drawn, minlength=4) / drawn.size, probs)
    assert np.array_equal(loaded(7)(state), drawn)
    assert not np.array_equal(loaded(8)(state), drawn)
    if algo == "DQN":
        assert probs.max() >= 0.5 + 0.5 / 4 - 1e-12 and probs.min() >= 0.5 / 4 - 1e-12


@pytest.mark.sb3
def test_stochastic_certify_on_a_gym_env_reproduces(tmp_path, models):
    common = ["--delta", "0.5", "--seed", "2", "--batch", "50", "--max-episodes", "150"]
    spec = f"sb3:stochastic:{models['DQN']}"
    _certify(f"gym:{GRID_ID}", spec, *common, "--out", tmp_path / "a")
    res = inproc("certify", "--check", tmp_path / "a" / "certificate.json")
    assert res.returncode == 0 and "reproduces" in res.stderr, res.stderr
    assert _read(tmp_path / "a")[0]["policy"]["sb3"]["actions"].startswith("sampled")


@pytest.mark.sb3
def test_in_the_continuous_world_a_zip_is_the_callable_of_its_predict(tmp_path):
    """paper-continuous.yaml, an untrained PPO of riskrl/PaperContinuous-v0 (seed 1), Monte
    Carlo of 500 episodes (seed 0): the zip's row equals a module:function wrapper's;
    stochastic: gives the same row twice (sampled from the seed's stream)."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    import riskrl.gym  # noqa: F401

    torch.set_num_threads(1)
    zip_path = tmp_path / "cont.zip"
    env = gym.make("riskrl/PaperContinuous-v0")
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=1, device="cpu").save(zip_path)
    (tmp_path / "wrapc.py").write_text(
        f"from stable_baselines3 import PPO\nmodel = PPO.load({str(zip_path)!r}, device='cpu')\n"
        "def act(states):\n    return model.predict(states, deterministic=True)[0]\n"
    )
    experiment = ROOT / "experiments" / "paper-continuous.yaml"
    rows = {}
    for name, policy in (
        ("zip", f"sb3:{zip_path}"), ("fn", f"{tmp_path / 'wrapc.py'}:act"),
        ("s1", f"sb3:stochastic:{zip_path}"), ("s2", f"sb3:stochastic:{zip_path}"),
    ):  # fmt: skip
        args = ["--method", "mc", "--set", "risk.mc_episodes=500", "--out", tmp_path / name]
        res = inproc("evaluate", experiment, policy, *args)
        assert res.returncode == 0, res.stderr
        rows[name] = pd.read_csv(tmp_path / name / "evaluation.csv").drop(columns="policy")
    pd.testing.assert_frame_equal(rows["zip"], rows["fn"])
    pd.testing.assert_frame_equal(rows["s1"], rows["s2"])
    assert rows["s1"]["policy_kind"].iloc[0] == "callable"


@pytest.mark.sb3
def test_bad_zips_are_one_line_exit_2(tmp_path, models):
    """Not a zip, a zip without SB3's data, the wrong class named, a zip whose weights are cut
    short (SB3's load fails), an algorithm the zip cannot tell: one line naming the file, exit 2,
    nothing written."""
    import zipfile

    (tmp_path / "junk.zip").write_text("not a zip")
    with zipfile.ZipFile(tmp_path / "nodata.zip", "w") as z:
        z.writestr("policy.pth", b"")
    with zipfile.ZipFile(models["PPO"]) as src, zipfile.ZipFile(tmp_path / "cut.zip", "w") as dst:
        for name in src.namelist():
            blob = src.read(name)
            dst.writestr(name, blob[: len(blob) // 2] if name == "policy.pth" else blob)
    with zipfile.ZipFile(models["PPO"]) as src, zipfile.ZipFile(tmp_path / "custom.zip", "w") as dst:
        for name in src.namelist():
            blob = src.read(name)
            if name == "data":
                data = json.loads(blob)
                data["policy_class"]["__module__"] = "my_package.policies"
                blob = json.dumps(data).encode()
            dst.writestr(name, blob)
    cases = [
        ("sb3:{t}/junk.zip", "junk.zip: not a readable SB3 model zip (BadZipFile)"),
        ("sb3:{t}/nodata.zip", "nodata.zip: no SB3 'data' entry"),
        ("sb3:DQN:{ppo}", "holds a PPO model (its policy class and settings), not DQN"),
        ("sb3:{t}/cut.zip", "cut.zip) failed:"),
        (
            "sb3:{t}/custom.zip",
            "the zip does not record its algorithm (its policy class is not one of SB3's)",
        ),
        ("sb3:{t}/none.zip", "no such file"),
    ]
    for spec, message in cases:
        spec = spec.format(t=tmp_path, ppo=models["PPO"])
        for args in (["certify", f"gym:{GRID_ID}", spec, "--delta", "0.1"], ["evaluate", PAPER, spec]):
            res = inproc(*args, "--out", tmp_path / "out")
            lines = errors(res)
            assert res.returncode == 2 and len(lines) == 1 and message in lines[0], (spec, res.stderr)
            assert "Traceback" not in res.stderr and not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------
# The VecEnv adapter


def _west_route(obs: np.ndarray) -> np.ndarray:
    """The paper worlds' West route: a grid's state indices or continuous (x, y) points -> actions."""
    if obs.ndim == 1:  # grid cells: W at S (1, 2), S down col 1, E at (6, 1); else S
        return np.select([obs == 10, obs == 49], [1, 3], 2)
    x, y = obs[:, 0], obs[:, 1]
    return np.where(y > 0.2, np.where(x > 0.18, 1, 2), 3)


@pytest.mark.sb3
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (GRID_ID, {"success_prob": 1.0, "max_steps": 9}),
        ("riskrl/PaperContinuous-v0", {"noise_std": 0.0, "max_steps": 9}),
    ],
    ids=["grid", "continuous"],
)
def test_the_vec_env_steps_as_dummy_vec_env_of_the_single_env(env_id, kwargs):
    """Without noise (a grid with success_prob 1, the continuous world with noise_std 0) the
    adapter and SB3's DummyVecEnv of gymnasium.make(id) agree step for step on 400 steps of 4
    copies under the West route with 30% uniform actions (seed 0): observations, rewards
    (float32), dones, every info (terminal_observation, TimeLimit.truncated; episodes end at
    the goal, in failure and at the cap) and reset_infos, values and types."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from riskrl.gym.sb3 import make_vec_env

    n = 4
    ours = make_vec_env(env_id, n, seed=3, **kwargs)
    ref = DummyVecEnv([lambda: gym.make(env_id, **kwargs)] * n)
    ref.seed(3)
    obs = ours.reset()
    assert np.array_equal(obs, ref.reset()) and ours.reset_infos == ref.reset_infos
    rng = np.random.default_rng(0)
    seen = {"goal": 0, "fail": 0, "truncated": 0}
    for _ in range(400):
        actions = np.where(rng.random(n) < 0.3, rng.integers(4, size=n), _west_route(obs))
        got, want = ours.step(actions), ref.step(actions)
        for a, b in zip(got[:3], want[:3], strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        for a, b in zip(got[3], want[3], strict=True):
            assert a.keys() == b.keys()
            for key in a:
                assert type(a[key]) is type(b[key]) and np.array_equal(a[key], b[key]), key
            if "terminal_observation" in a:
                seen[a["outcome"]] += 1
        assert ours.reset_infos == ref.reset_infos
        obs = got[0]
    assert min(seen.values()) > 0, seen


@pytest.mark.sb3
def test_the_vec_env_episodes_have_the_exact_outcome_probabilities():
    """With noise (the paper grid, success_prob 0.9, cap 100): a fixed policy's episodes on 16
    copies, seed 5, 2,500 steps (40,000 copy-steps, 4,433 episodes): the failure fraction within
    4 sd of the exact P_fail of that policy (riskrl's absorbing chain) -- the same-step reset
    leaves the dynamics of each episode as the single env's."""
    pytest.importorskip("stable_baselines3")
    from riskrl.base.config import load_experiment
    from riskrl.gym.sb3 import make_vec_env
    from riskrl.worlds import world_of

    world = world_of(load_experiment(PAPER))
    policy = np.full(64, 2, dtype=np.int64)  # the East route: E along row 1, S down col 6, W along row 6
    policy[8:14], policy[48:56] = 3, 1
    exact = world.exact_values(policy[None])
    p_fail = float(np.asarray(exact["p_fail_exact"]).reshape(-1)[0])
    env = make_vec_env(GRID_ID, 16, seed=5)
    obs = env.reset()
    fails = episodes = 0
    for _ in range(2500):
        obs, _, done, infos = env.step(policy[obs])
        for i in np.flatnonzero(done):
            episodes += 1
            fails += infos[i]["outcome"] == "fail"
    sd = np.sqrt(p_fail * (1 - p_fail) / episodes)
    assert episodes > 4000 and abs(fails / episodes - p_fail) < 4 * sd, (fails / episodes, p_fail, episodes)


@pytest.mark.sb3
def test_an_id_without_a_native_vector_env_is_refused():
    pytest.importorskip("stable_baselines3")
    from riskrl.gym.sb3 import make_vec_env

    with pytest.raises(ValueError, match="no native vector env"):
        make_vec_env("riskrl/Finite-v0", 2, experiment=ROOT / "experiments" / "finite-example.yaml")
