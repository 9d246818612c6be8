"""The test harness of every hopper package: domain ids, processes under test, waiting, markers.

``domains`` claims a ROS domain id from the tests' range (disjoint from the one terminals derive),
``processes`` starts and stops the commands under test and waits on the graph, and ``plugin`` is
the pytest plugin that applies both to every test process. Pure Python; pytest only in ``plugin``.
"""

from hopper_common.testing.domains import TEST_DOMAIN_IDS, USER_DOMAIN_IDS, DomainClaim, claim_domain_id, isolate
from hopper_common.testing.processes import Launcher, Process, python_module, ros2_run, run_node, wait_until

__all__ = ["TEST_DOMAIN_IDS", "USER_DOMAIN_IDS", "DomainClaim", "Launcher", "Process", "claim_domain_id", "isolate",
           "python_module", "ros2_run", "run_node", "wait_until"]
