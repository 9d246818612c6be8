#!/usr/bin/env python3
"""Static checks of docker/ (no Docker engine runs here): what can be verified without building.

- the Dockerfile parses, starts from the official ROS 2 Jazzy image, and every COPY source exists;
- its pip install takes requirements.txt (so the image uses the same pins), minus the ROS wheels;
- compose.yaml parses, builds with that Dockerfile, and runs executables and config files that the
  workspace really installs (console_scripts in setup.py, files under config/).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import yaml
from dockerfile_parse import DockerfileParser

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "ros2_ws" / "src"


def console_scripts(package: str) -> set[str]:
    setup = (SRC / package / "setup.py").read_text()
    return set(re.findall(r'"([A-Za-z0-9_]+)\s*=\s*[A-Za-z0-9_.]+:[A-Za-z0-9_]+"', setup))


def check_dockerfile(problems: list[str]) -> None:
    parser = DockerfileParser(path=str(ROOT / "docker" / "Dockerfile"))
    instructions = parser.structure
    if not instructions:
        problems.append("docker/Dockerfile has no instructions")
        return
    if not parser.baseimage.startswith("ros:jazzy"):
        problems.append(f"Dockerfile base image is {parser.baseimage!r}, expected the official ros:jazzy")
    for instruction in instructions:
        if instruction["instruction"] == "COPY":
            *sources, _destination = instruction["value"].split()
            for source in sources:
                if not (ROOT / source).exists():
                    problems.append(f"Dockerfile line {instruction['startline'] + 1}: COPY source {source} does not exist")
    runs = " ".join(i["value"] for i in instructions if i["instruction"] == "RUN")
    if "requirements.txt" not in runs or "pip3 install" not in runs:
        problems.append("Dockerfile does not pip-install from requirements.txt: the image would not use the same pins")
    if "colcon build" not in runs:
        problems.append("Dockerfile does not build the workspace with colcon")


def check_compose(problems: list[str]) -> None:
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    services = compose.get("services", {})
    for name in ("sim", "policy"):
        if name not in services:
            problems.append(f"compose.yaml has no service {name!r}")
    for name, service in services.items():
        build = service.get("build", {})
        dockerfile = (ROOT / "docker" / build.get("context", ".") / build.get("dockerfile", "Dockerfile")).resolve()
        if not dockerfile.exists():
            problems.append(f"compose service {name}: Dockerfile {dockerfile} does not exist")
        command = service.get("command", [])
        if command[:2] == ["ros2", "run"]:
            package, executable = command[2], command[3]
            if executable not in console_scripts(package):
                problems.append(f"compose service {name}: {package} installs no executable {executable}")
        for arg in command:
            match = re.search(r"share/([a-z_]+)/config/([\w.]+)$", arg)
            if match and not (SRC / match.group(1) / "config" / match.group(2)).exists():
                problems.append(f"compose service {name}: {match.group(1)}/config/{match.group(2)} does not exist")
        if service.get("environment", {}).get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
            problems.append(f"compose service {name}: DDS discovery is not kept on the host")


def main() -> int:
    problems: list[str] = []
    check_dockerfile(problems)
    check_compose(problems)
    for problem in problems:
        print(f"check_docker: {problem}", file=sys.stderr)
    print(f"check_docker: {'FAILED' if problems else 'ok'} (static checks only; the image was not built here)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
