"""``fleet-key``: create or check the fleet's MAVLink 2 signing key (docs/network.md).

    fleet-key new PATH [--force]     # 32 random bytes, hex, file mode 0600; refuses to overwrite
    fleet-key check PATH             # exit 0 when the file is a usable key (prints its fingerprint)

The same file is given to ``uav-agent``, ``simplant-world`` and ``fleet-launch`` as ``--key``.
"""
from __future__ import annotations

import argparse
import hashlib
import sys

from agent.link.signing import KeyFileError, load_key, new_key_file


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"fleet-key: error: {message}\n")


def fingerprint(key: bytes) -> str:
    """First 8 bytes of SHA-256 of the key, hex (safe to print; the key is not)."""
    return hashlib.sha256(key).hexdigest()[:16]


def main(argv=None) -> int:
    p = _Parser(prog="fleet-key", description="Create or check the fleet's MAVLink signing key.")
    sub = p.add_subparsers(dest="cmd", required=True)
    n = sub.add_parser("new", help="create a key file (mode 0600)")
    n.add_argument("path")
    n.add_argument("--force", action="store_true", help="overwrite an existing file")
    c = sub.add_parser("check", help="check a key file")
    c.add_argument("path")
    for s in (n, c):
        s.error = p.error
    a = p.parse_args(argv)
    if a.cmd == "new":
        try:
            key = new_key_file(a.path, force=a.force)
        except FileExistsError:
            print(f"fleet-key: error: {a.path!r} exists (use --force to overwrite)", file=sys.stderr)
            return 2
        except OSError as e:
            print(f"fleet-key: error: {a.path!r}: {e.strerror or e}", file=sys.stderr)
            return 2
        print(f"fleet-key: wrote {a.path} (fingerprint {fingerprint(key)})")
        return 0
    try:
        key = load_key(a.path)
    except KeyFileError as e:
        print(f"fleet-key: error: {e}", file=sys.stderr)
        return 2
    print(f"fleet-key: {a.path} ok (fingerprint {fingerprint(key)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
