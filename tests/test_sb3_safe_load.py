"""Loading a trained SB3 model is safe by default: nothing in the model folder is unpickled.

A payload planted in a model folder (a ``:serialized:`` entry in the zip's ``data`` and a malicious
``vecnormalize_0.pkl``) is not executed by ``make_agent("sb3", path=...)``, and the loaded policy
still scores the trained policy's J; with ``allow_pickle=True`` the same payload does run, which
shows the test can fail.
"""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from helpers import episode_cost

from agents import make_agent
from agents.sb3_common import write_manifest
from train.sb3_train import train

FAST = {
    "ppo": ["n_envs=8", "hyperparams.n_steps=32", "hyperparams.batch_size=64", "hyperparams.n_epochs=2"],
    "sac": ["n_envs=4", "hyperparams.learning_starts=100", "hyperparams.train_freq=4", "hyperparams.gradient_steps=2"],
    "ddpg": ["n_envs=4", "hyperparams.learning_starts=100", "hyperparams.train_freq=4", "hyperparams.gradient_steps=2"],
}
SMALL = ["eval_freq=256", "checkpoint_freq=256", "eval_episodes=2", "rounds=1"]


class _Payload:
    """Unpickling this creates ``marker``: the stand-in for arbitrary code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _plant(model_dir: Path, marker: Path) -> None:
    """A ``:serialized:`` payload in ``model_0.zip``'s ``data`` and a payload ``vecnormalize_0.pkl``."""
    src = model_dir / "model_0.zip"
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    data["observation_space"] = {":type:": "<class 'object'>", ":serialized:": blob}
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(src, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    (model_dir / "vecnormalize_0.pkl").write_bytes(pickle.dumps(_Payload(marker)))


@pytest.mark.parametrize(
    "algo, mode, extra",
    [("ppo", "shared", ["norm_obs=true", "frame_stack=2"]), ("sac", "centralised", ["norm_obs=true"])],
)
def test_payload_in_model_folder_is_not_executed(algo: str, mode: str, extra: list[str], tmp_path: Path) -> None:
    run = train(algo, mode, "paper", 256, out=tmp_path, hp=[*FAST[algo], *SMALL, *extra], run_name="r")
    J_trusted = episode_cost(make_agent("sb3", path=run, allow_pickle=True))  # SB3's own loader, before planting
    meta = json.loads((run / "final" / "meta.json").read_text())
    assert meta["obs_norm"] == ["vecnormalize_0.npz"] and (run / "final" / "vecnormalize_0.npz").exists()

    marker = tmp_path / "payload_ran"
    _plant(run / "final", marker)
    with pytest.raises(ValueError, match=r"final/model_0\.zip: .*manifest\.json recorded"):
        make_agent("sb3", path=run)  # the manifest's hashes catch the planted files first
    write_manifest(run / "final")  # whoever can plant files can rewrite the manifest: pickle-free still
    agent = make_agent("sb3", path=run)  # the default: safe
    J = episode_cost(agent)
    assert not marker.exists(), "the default load path executed a pickle"
    assert J == J_trusted  # bit for bit: the trained policy, through the same pipeline
    assert np.isfinite(J) and J > 0

    with pytest.raises(Exception):  # noqa: B017 - the opt-in path runs the payload (and then fails)
        make_agent("sb3", path=run, allow_pickle=True)
        episode_cost(make_agent("sb3", path=run, allow_pickle=True))
    assert marker.exists(), "allow_pickle=True should have unpickled the planted payload"


def test_file_names_in_metadata_must_be_plain(tmp_path: Path) -> None:
    run = train("ppo", "centralised", "paper", 256, out=tmp_path, hp=[*FAST["ppo"], *SMALL], run_name="r")
    meta_path = run / "final" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["models"] = ["../../r/best/model_0.zip"]
    meta_path.write_text(json.dumps(meta))
    write_manifest(run / "final")  # (else the manifest refuses the edited meta.json first)
    with pytest.raises(ValueError, match="plain file name"):
        make_agent("sb3", path=run / "final")
    (run / "checkpoints" / "latest").write_text("../../elsewhere\n")  # not used as a path
    (run / "final" / "meta.json").unlink()
    make_agent("sb3", path=run)  # falls back to best/, ignoring the bad latest


def test_old_model_needs_allow_pickle(tmp_path: Path) -> None:
    run = train("ppo", "centralised", "paper", 256, out=tmp_path, hp=[*FAST["ppo"], *SMALL], run_name="r")
    meta_path = run / "final" / "meta.json"
    meta = json.loads(meta_path.read_text())
    del meta["policy"], meta["obs_norm"]  # as written before safe loading existed (and manifests)
    meta_path.write_text(json.dumps(meta))
    (run / "final" / "manifest.json").unlink()
    with pytest.raises(ValueError, match="allow_pickle=True"):
        make_agent("sb3", path=run)
    assert np.isfinite(episode_cost(make_agent("sb3", path=run, allow_pickle=True)))
