from glob import glob

from setuptools import find_packages, setup

package_name = "hopper_driver"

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
    description="CAN driver for the real hopper.",
    license="BSD-3-Clause",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "driver_node = hopper_driver.driver_node:main",
            "calibrate = hopper_driver.calibrate:main",
        ],
    },
)
