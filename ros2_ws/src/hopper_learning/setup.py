from glob import glob

from setuptools import find_packages, setup

package_name = "hopper_learning"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hopper dev",
    maintainer_email="dev@hopper.local",
    description="Dynamics learning, iLQR and policy distillation from recorded bags.",
    license="BSD-3-Clause",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "train_policies = hopper_learning.cli.train_policies:main",
            "optimize = hopper_learning.cli.optimize:main",
            "evaluate = hopper_learning.cli.evaluate:main",
            "ppo = hopper_learning.cli.ppo:main",
            "experiment = hopper_learning.cli.experiment:main",
            "report = hopper_learning.cli.report:main",
            "pipeline = hopper_learning.cli.pipeline:main",
            "distill_rollouts = hopper_learning.cli.distill_rollouts:main",
            "learn_on_robot = hopper_learning.cli.learn_on_robot:main",
            "next_policy = hopper_learning.cli.next_policy:main",
            "nominal_traj_plot = hopper_learning.cli.nominal_traj_plot:main",
            "excite = hopper_learning.cli.excite:main",
            "identify = hopper_learning.cli.identify:main",
        ],
    },
)
