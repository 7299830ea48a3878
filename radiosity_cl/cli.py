"""``radiosity-cl`` command line: devices | render | solve | bench | profile.

Why: one entry point whose subcommands live next to the code they drive. Each subcommand
module exposes ``add_arguments(parser)`` and ``run(args) -> int``; this file only wires them,
handles ``--device``/``--define``/logging, and turns :class:`RadiosityError` into one clear
line on stderr with exit code 2 (never a traceback for bad input).
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys

from .errors import RadiosityError

#: subcommand -> (module, help). Modules are imported lazily so `devices` never builds kernels.
SUBCOMMANDS = {
    "devices": ("radiosity_cl.cli", "list OpenCL devices"),
    "render": ("radiosity_cl.render.cli", "render a scene to EXR/PNG"),
    "solve": ("radiosity_cl.radiosity.cli", "run the radiosity pass and save a solution file"),
    "profile": ("radiosity_cl.render.profile_cli", "render and print a per-kernel timing table"),
    "bench": ("radiosity_cl.bench.cli", "benchmark methods x scenes x devices (speed against error)"),
}


def add_device_argument(p: argparse.ArgumentParser):
    p.add_argument(
        "--device",
        default=None,
        help="OpenCL device: index, name substring, 'cpu:split=N' for N sub-devices, or 'all' or a "
        "comma-separated list of these (several devices share every job as one pool) "
        "(default: $RADIOSITY_CL_DEVICE, then $PYOPENCL_CTX, then the PoCL CPU device)",
    )


def add_define_argument(p: argparse.ArgumentParser):
    p.add_argument(
        "-D",
        "--define",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a scene <default> parameter (repeatable)",
    )


def parse_defines(items) -> dict[str, str]:
    out = {}
    for item in items or ():
        if "=" not in item:
            raise RadiosityError(f"--define {item!r}: expected NAME=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = v
    return out


# {{{ devices


def add_arguments(p):  # the `devices` subcommand
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    from .device.devices import describe, discover

    infos = [describe(d, i).as_dict() for i, d in enumerate(discover())]
    if args.json:
        print(json.dumps(infos, indent=2))
        return 0
    if not infos:
        print("no OpenCL devices found (install the PoCL CPU device: pip install 'pyopencl[pocl]')")
        return 1
    for d in infos:
        print(f"[{d['index']}] {d['name']}  ({d['device_type']})")
        print(f"    platform     : {d['platform']}")
        print(f"    vendor       : {d['vendor']}")
        print(f"    OpenCL       : {d['opencl_version']}")
        print(f"    driver       : {d['driver_version']}")
        print(f"    compute units: {d['compute_units']}")
        print(f"    global memory: {d['global_mem_bytes'] / 2**30:.2f} GiB")
        print(f"    max alloc    : {d['max_alloc_bytes'] / 2**30:.2f} GiB")
        print(f"    fp64         : {'yes' if d['fp64'] else 'no'}")
    return 0


# }}}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only *command*'s module is imported (so one subcommand's import cost or
    missing optional dependency never affects another)."""
    from . import __version__

    parser = argparse.ArgumentParser(prog="radiosity-cl", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"radiosity-cl {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        if name != command:
            sub.add_parser(name, help=help_text, add_help=False)
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if not module.startswith(str(exc.name)):  # a real bug inside an existing module must surface
                raise
            sp = sub.add_parser(name, help=help_text)
            sp.set_defaults(_run=lambda a, _e=exc, _n=name: _unavailable(_n, _e))
            continue
        sp = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(sp)
        sp.set_defaults(_run=mod.run)
    return parser


def _unavailable(name, exc) -> int:
    print(
        f"radiosity-cl: error: the '{name}' command is not available in this build ({exc})", file=sys.stderr
    )
    return 2


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "_run", None):
        parser.print_help()
        return 1
    try:
        return int(args._run(args) or 0)
    except RadiosityError as exc:
        print(f"radiosity-cl: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("radiosity-cl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
