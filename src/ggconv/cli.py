"""The ``ggconv`` command line: parse, call the library, print. Bad input: one ``error:`` line, exit 2."""
from __future__ import annotations

import argparse
import json
import sys

from . import __version__
from .errors import GGConvError

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one ``error:`` line (exit 2) instead of a usage dump."""

    def error(self, message):
        raise GGConvError(f"{message} (see '{self.prog} --help')")


def _info(args) -> int:
    from .mesh import load_mesh, mesh_report

    mesh = load_mesh(args.mesh)
    from .operators import build_operators  # torch loads only once the mesh is known to be good

    report = mesh_report(mesh)
    ops = build_operators(mesh, args.weights, cache=not args.no_cache)
    report["weights"] = ops.weight_stats()
    report["laplacian_norm_bound"] = ops.norm_bound
    report["warnings"] = list(mesh.warnings)
    if args.json:
        print(json.dumps(report))
        return 0
    for message in mesh.warnings:
        print(f"warning: {message}", file=sys.stderr)
    w = report["weights"]
    lines = [
        f"mesh            {args.mesh}",
        f"vertices        {report['n_vertices']} computational ({report['n_vertices_input']} in the file)",
        f"faces           {report['n_faces']} ({report['n_triangles']} triangles), {report['n_edges']} edges",
        f"components      {report['n_components']}",
        f"boundary loops  {report['n_boundary_loops']}",
        f"genus           {report['genus'] if report['genus'] is not None else 'n/a'}",
        f"weights         {w['kind']}: {w['n_negative_clamped']} negative clamped to 0, "
        f"{w['n_zero_degree']} vertices of zero degree",
        f"||L||_2         <= {ops.norm_bound:.6f}",
    ]
    print("\n".join(lines))
    return 0


def _add_info(sub) -> None:
    info = sub.add_parser("info", help="counts, topology and operator statistics of a mesh")
    info.add_argument("mesh", metavar="MESH", help="OBJ/PLY/OFF/STL/GLB file, or builtin:NAME")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.add_argument("--weights", choices=("robust", "cotan", "uniform"), default="robust",
                      help="edge weights of the Laplacian (default: robust)")
    info.add_argument("--no-cache", action="store_true", help="do not read or write the operator cache")
    info.set_defaults(run=_info)


# Each command contributes one ``_add_<name>(sub)`` function; they are listed here in help order.
_COMMANDS = [_add_info]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ggconv", description="Generalized graph convolutions and G-GNNs on 3D meshes.")
    parser.add_argument("--version", action="version", version=f"ggconv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 0
        return args.run(args)
    except GGConvError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
