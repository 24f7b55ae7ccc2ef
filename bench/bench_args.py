"""The command line the bench scripts share: their numeric options and ``--json`` (one JSON
object on stdout), the description the script's first docstring line."""
from __future__ import annotations

import argparse


def bench_args(doc: str, argv, **options) -> argparse.Namespace:
    """``--NAME`` for each ``name=default`` (typed as its default; ``_`` written ``-``) and ``--json``."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    for name, default in options.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default,
                       help=f"default {default}")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    return p.parse_args(argv)
