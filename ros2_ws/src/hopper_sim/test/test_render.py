"""Rendering: the GIF shows the leg where the state puts it, the plot and CLI write files."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from hopper_common.robot import SIM
from hopper_common.state import X0_1
from hopper_sim.render import FOOT_AIR, FOOT_CONTACT, load_rollout, main, render_frames, write_gif


def test_frames_follow_the_state_and_the_contact_flag():
    up = X0_1.copy()
    down = X0_1.copy()
    down[0], down[6] = 0.1, 1.0
    frames = render_frames(np.stack([up, down]), SIM, every=1, size=200)
    pixels = [np.asarray(f) for f in frames]
    assert np.any(np.all(pixels[0] == FOOT_AIR, axis=-1))
    assert np.any(np.all(pixels[1] == FOOT_CONTACT, axis=-1))
    assert not np.any(np.all(pixels[0] == FOOT_CONTACT, axis=-1))


def test_gif_and_cli_from_an_npz(tmp_path):
    states = np.tile(X0_1, (20, 1))
    states[:, 0] = np.linspace(0.2, 0.1, 20)
    np.savez(tmp_path / "roll.npz", states=states, actions=np.zeros((19, 2)), terrain=np.array([-0.02, 0.1]))
    assert main([str(tmp_path / "roll.npz")]) == 0
    with Image.open(tmp_path / "roll.gif") as gif:
        assert gif.n_frames == 10
    assert (tmp_path / "roll.png").stat().st_size > 10_000
    assert write_gif(states, tmp_path / "x" / "a.gif", SIM, every=5).exists()


def test_bad_rollout_files_are_named(tmp_path):
    np.savez(tmp_path / "bad.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="no 'states'"):
        load_rollout(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="shape"):
        render_frames(np.zeros((3, 6)), SIM)
    with pytest.raises(SystemExit):
        main([str(tmp_path / "bad.npz")])
