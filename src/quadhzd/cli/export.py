"""``quadhzd export FILE --format json|csv|c-header -o OUT``: what an embedded controller needs
from a gait file (:mod:`quadhzd.io.export`).  Hook with ``register(subparsers)``.

Exit codes: 0 written, 2 bad input (output path, gait file, format; one line on stderr).
"""

from __future__ import annotations

from ..io.export import FORMATS, SUFFIX, export_gait
from .common import OK, check_out, stem


def cmd_export(args):
    output = check_out(args, args.output or stem(args.file) + SUFFIX[args.format],
                       "-o/--output", [args.file], explicit=args.output is not None)  # before any work
    out, doc = export_gait(args.file, output, fmt=args.format)
    print(f"wrote {out} ({args.format}, {doc['controller']} controller, "
          f"{len(doc['domains'])} domains, Bezier degree {doc['bezier']['degree']})")
    return OK


def register(subparsers):
    p = subparsers.add_parser("export", help="write what an embedded controller needs from a "
                                             "gait file (JSON, CSV or a C header)")
    p.add_argument("file", help="gait file (.npz)")
    p.add_argument("--format", default="json", choices=FORMATS,
                   help="json (default; documented in quadhzd.io.export), csv (one row per "
                        "number) or c-header (static const arrays and #defines)")
    p.add_argument("-o", "--output", help="file to write (default <gait>.json, .csv or .h in "
                                          "the current folder; an existing one only with --force); "
                                          "never the input")
    p.add_argument("--force", action="store_true", help="replace the default output if it exists")
    p.set_defaults(func=cmd_export)
