from glob import glob

from setuptools import find_packages, setup

package_name = "hopper_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        # The bundled policies (hopper_learning supplies default_feedback.policy.safetensors).
        ("share/" + package_name + "/policies", glob("policies/*.policy.safetensors")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hopper dev",
    maintainer_email="dev@hopper.local",
    description="policy_node and the bag recorder.",
    license="BSD-3-Clause",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "policy_node = hopper_controller.policy_node:main",
            "recorder_node = hopper_controller.recorder_node:main",
            "record = hopper_controller.record_cli:main",
            "operator = hopper_controller.operator_node:main",
        ],
    },
)
