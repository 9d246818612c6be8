"""What every hopper_learning test needs: the message definitions for bags, built or not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hopper_common.bag.rollout import MSG_DIR_ENV

SRC_MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


@pytest.fixture(autouse=True)
def msg_dir_env(monkeypatch: pytest.MonkeyPatch) -> None:
    try:
        from ament_index_python.packages import get_package_share_directory

        get_package_share_directory("hopper_msgs")
    except Exception:  # not built yet: use the source tree's .msg files
        if not os.environ.get(MSG_DIR_ENV):
            monkeypatch.setenv(MSG_DIR_ENV, str(SRC_MSG_DIR))
