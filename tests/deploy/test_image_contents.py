"""What the image's ``pip install .`` sees is enough for a complete package.

The Dockerfile copies only some paths into the image and installs them as a
regular (non-editable) wheel, unlike the editable install here. This test
copies exactly the Dockerfile's COPY sources into an empty folder, builds the
wheel there the same way, and checks that every file of the packages made it
in (Markdown aside) -- a data file whose type is missing from
``package-data`` (say a new kind of preset file) would otherwise only show up
as a crash on the cluster.
"""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest
from deploy_helpers import DEPLOY, REPO


def _copied_sources() -> list[str]:
    sources = []
    for line in (DEPLOY / "Dockerfile").read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "COPY":
            sources.extend(p for p in parts[1:-1] if not p.startswith("--"))
    return sources


def _project_files() -> list[str]:
    # Tracked files plus new ones not ignored: what a commit of this tree holds.
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, text=True, check=True,
    ).stdout
    return [line for line in out.splitlines() if (REPO / line).is_file()]


@pytest.mark.timeout(120)
def test_wheel_built_from_the_image_sources_holds_every_package_file(tmp_path):
    if shutil.which("git") is None:
        pytest.fail("git is needed to list the project's files")
    context = tmp_path / "context"
    context.mkdir()
    for source in _copied_sources():
        src = REPO / source
        if src.is_dir():
            shutil.copytree(src, context / source, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (context / source).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, context / source)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         str(context), "-w", str(tmp_path / "dist")],
        cwd=context, check=True, capture_output=True, text=True,
    )
    (wheel,) = (tmp_path / "dist").glob("duo_cyberoctopus-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
        scripts = configparser.ConfigParser()
        scripts.read_string(archive.read(entry_points).decode())

    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    packages = [p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]]
    wanted = [
        f for f in _project_files() if f.split("/", 1)[0] in packages and not f.endswith(".md")
    ]
    assert wanted, "no package files found"
    missing = sorted(set(wanted) - names)
    assert not missing, f"not in the wheel the image installs: {missing}"
    assert scripts["console_scripts"]["duo"] == project["project"]["scripts"]["duo"]
