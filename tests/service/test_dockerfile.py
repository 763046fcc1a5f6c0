"""The Dockerfile's properties, read from its text (no image is built here):
every base image pinned by digest, every Debian package by version, two
stages with no compiler in the final one, uid 1000 under tini, the install
steps of ``.ci/run``, and a documented run command whose token the service
accepts."""
from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

from service.settings import token_problem

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = (ROOT / "Dockerfile").read_text()


def _stages() -> list[str]:
    """The text of each build stage (from its FROM to the next)."""
    body = "\n".join(line for line in DOCKERFILE.splitlines() if not line.lstrip().startswith("#"))
    parts = re.split(r"(?m)^FROM ", body)[1:]
    return ["FROM " + part for part in parts]


def _apt_packages(stage: str) -> list[str]:
    out = []
    for command in re.findall(r"apt-get install ([^&\n\\]*)", stage):
        out += [word for word in command.split() if not word.startswith("-")]
    return out


def test_two_stages_each_pinned_by_digest():
    stages = _stages()
    assert len(stages) == 2, stages
    for stage in stages:
        image = stage.split()[1]
        assert re.fullmatch(r"[\w.:/-]+@sha256:[0-9a-f]{64}", image), image


def test_debian_packages_pinned_by_version_and_no_compiler_in_the_final_image():
    build, final = _stages()
    packages = _apt_packages(build) + _apt_packages(final)
    assert packages and all(re.fullmatch(r"[a-z0-9.+-]+=[0-9][\w.+:~-]*", p) for p in packages), packages
    assert any(p.startswith("build-essential=") for p in _apt_packages(build))
    assert [p.split("=")[0] for p in _apt_packages(final)] == ["tini"]
    assert "COPY --from=build /opt/venv /opt/venv" in final
    assert "pip install" not in final  # nothing is compiled there


def test_final_image_runs_as_uid_1000_under_tini():
    final = _stages()[-1]
    assert "--uid 1000" in final and re.search(r"(?m)^USER (1000|biaxdem)\s*$", final)
    assert 'ENTRYPOINT ["/usr/bin/tini", "--"]' in final
    assert final.rstrip().splitlines()[-1].startswith("CMD [\"biaxdem\", \"serve\"")


def test_install_steps_are_those_of_ci_run():
    # the same commands, quiet flags and the venv's path apart
    ci = (ROOT / ".ci" / "run").read_text().replace(" -q", "")
    build = _stages()[0].replace("/opt/venv/bin/", "")
    for step in ("python3 -m venv", "python -m pip install --upgrade pip", "pip install ."):
        assert step in ci, step
        assert step in build, step


def test_documented_run_command_has_a_token_the_service_accepts():
    lines = [line.lstrip("#").strip() for line in DOCKERFILE.splitlines()]
    k = next(i for i, line in enumerate(lines) if line.startswith("docker run"))
    command = []
    while True:  # the command and its continuation lines
        command.append(lines[k].rstrip("\\").strip())
        if not lines[k].endswith("\\"):
            break
        k += 1
    words = shlex.split(" ".join(command))
    envs = dict(w.split("=", 1) for w, prev in zip(words[1:], words) if prev == "-e")
    token = envs["BIAXDEM_TOKEN"]
    generated = re.fullmatch(r"\$\(python3 -c (.+)\)", token)
    if generated:  # the documented way: run the very generator the comment shows
        code = shlex.split(generated.group(1))[0]
        token = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert token_problem(token) is None, token
    assert "BIAXDEM_TRUSTED_HOSTS" in envs
