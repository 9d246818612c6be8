from setuptools import find_packages, setup

package_name = "hopper_emulator"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hopper dev",
    maintainer_email="dev@hopper.local",
    description="The hopper emulated at the CAN level on hopper_sim's physics.",
    license="BSD-3-Clause",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "emulator = hopper_emulator.cli:main",
        ],
    },
)
