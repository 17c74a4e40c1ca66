#!/usr/bin/env python3
"""Run a ``duo run`` command line, or resume the run it started before.

Usage::

    duo-resume-or-start duo run --preset paper --address auto --run-dir /home/ray/runs

A job that is restarted after a crash (a KubeRay RayJob retry, a re-run of a
cluster-launcher job) runs its entrypoint again. Run as is, ``duo run
--preset paper`` would then start a second run from scratch and leave the
first one's hours of evaluations unused. This wrapper first looks in the
store the command writes to: if it holds a run that is not COMPLETE and whose
stored configuration is the one this command would start (all settings but
``dispatch.*``, which a resume may change), it runs
``duo run --resume RUN`` with the rest of the command's options
(``--address``, ``--workers``, ``--run-dir``, ``--quiet``, ...) instead.
Otherwise it runs the command unchanged. The latest such run wins when there
are several.

It decides and then ``exec``s, so the job's exit status and logs are
``duo run``'s own. An unreadable store is an error (exit 1), never a reason
to start over. Installed in the image as ``/usr/local/bin/duo-resume-or-start``
(deploy/Dockerfile); used by deploy/kuberay/rayjob.yaml.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

#: Options of `duo run` (coordinator/cli_commands.py) that define a *new*
#: run's configuration; each takes a value. A resume must not repeat them.
CONFIG_OPTIONS = ("--config", "-c", "--preset", "-p", "--set", "-s")


def _duo_run_parser() -> argparse.ArgumentParser:
    # What decides which run a command line means; everything else on the
    # line (--address, --workers, --quiet, --report, ...) is passed on as is.
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--config", "-c", type=Path)
    parser.add_argument("--preset", "-p")
    parser.add_argument("--set", "-s", dest="overrides", action="append", default=[])
    parser.add_argument("--run-dir", type=Path)
    parser.add_argument("--resume")
    return parser


def _without_config_options(args: list[str]) -> list[str]:
    """``args`` less the CONFIG_OPTIONS and their values (``--opt v`` or ``--opt=v``)."""
    kept, skip = [], False
    for token in args:
        if skip:
            skip = False
        elif token in CONFIG_OPTIONS:
            skip = True
        elif not token.startswith("--") or token.partition("=")[0] not in CONFIG_OPTIONS:
            kept.append(token)
    return kept


def plan(command: list[str]) -> tuple[list[str], str]:
    """The command line to execute for ``command`` (``["duo", "run", ...]``), and why.

    Raises:
        ValueError: ``command`` is not a ``duo run`` command line, or it is
            one that ``duo run`` itself would refuse (bad configuration).
        coordinator.store.StorageError: the store exists but cannot be read.
    """
    from coordinator.config import ConfigError, load_config
    from coordinator.read_api import list_runs
    from coordinator.store.records import RUN_COMPLETE

    if command[:2] != ["duo", "run"]:
        raise ValueError(f"expected a `duo run ...` command line, got {' '.join(command)!r}")
    args, _ = _duo_run_parser().parse_known_args(command[2:])
    if args.resume is not None:
        return command, f"the command already resumes run {args.resume}"
    overrides = list(args.overrides)
    if args.run_dir is not None:
        overrides.append(f"run_dir={str(args.run_dir)!r}")
    try:
        config = load_config(args.config, args.preset, overrides)
    except ConfigError as err:
        raise ValueError(str(err)) from None
    root = config.run_dir
    if not (root / "duo.sqlite").exists():
        return command, f"no store in {root} yet: starting a new run"

    def identity(run_config) -> dict:
        return run_config.model_dump(mode="json", exclude={"dispatch", "run_dir"})

    wanted = identity(config)
    unfinished = [
        run for run in list_runs(root)
        if run.status != RUN_COMPLETE and identity(run.config) == wanted
    ]
    if not unfinished:
        return command, f"no unfinished run with this configuration in {root}: starting a new run"
    run = unfinished[-1]
    rest = _without_config_options(command[2:])
    if args.run_dir is None:
        rest += ["--run-dir", str(root)]
    resume = ["duo", "run", "--resume", run.id, *rest]
    return resume, f"resuming run {run.id} ({run.status}, same configuration) in {root}"


def main(argv: list[str] | None = None) -> None:
    command = list(sys.argv[1:] if argv is None else argv)
    from coordinator.store import StorageError

    try:
        final, reason = plan(command)
    except (ValueError, StorageError) as err:
        print(f"duo-resume-or-start: error: {err}", file=sys.stderr)
        raise SystemExit(2 if isinstance(err, ValueError) else 1) from None
    print(f"duo-resume-or-start: {reason}", file=sys.stderr, flush=True)
    print(f"duo-resume-or-start: exec {' '.join(final)}", file=sys.stderr, flush=True)
    os.execvp(final[0], final)


if __name__ == "__main__":
    main()
