"""Every policy kind by the name its files and the ``policy_kind`` parameter use."""

from __future__ import annotations

from .base import Policy
from .networks import FeedbackNetPolicy, TorqueNetPolicy
from .pd_hop import PdHopPolicy
from .tvlg import TvlgPolicy

POLICY_CLASSES: dict[str, type[Policy]] = {
    cls.kind: cls for cls in (FeedbackNetPolicy, TorqueNetPolicy, TvlgPolicy, PdHopPolicy)
}
