from setuptools import find_packages, setup

package_name = "hopper_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["fastdds_loopback.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hopper dev",
    maintainer_email="dev@hopper.local",
    description="Shared robot parameters, state layout, topic names, bag I/O and policy files.",
    license="BSD-3-Clause",
    extras_require={"test": ["pytest"]},
    # Loaded by pytest in every package's tests: domain ids, markers, reruns, process fixtures.
    entry_points={"console_scripts": [], "pytest11": ["hopper_testing = hopper_common.testing.plugin"]},
)
