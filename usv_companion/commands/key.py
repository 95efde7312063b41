"""Create a MAVLink 2 signing key file (64 hex digits, readable by its owner only) for
`link.signing.key_file` and `sitl.signing.key_file`.

Random by default; with --passphrase the key is the SHA-256 of a passphrase read from the
terminal, the key MAVProxy's `signing setup PASSPHRASE` installs on the autopilot. The key
itself is never printed.
"""

from __future__ import annotations

import argparse
import getpass
import os
import secrets
import sys
from pathlib import Path

from usv_companion.mavlink.signing import key_from_passphrase


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out", metavar="KEYFILE", help="file to create")
    p.add_argument(
        "--passphrase", action="store_true", help="derive the key from a passphrase (prompted)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing file")


def write_key(path: Path, key: bytes, force: bool = False) -> None:
    """Write `key` as hex to a new file of mode 0600 (FileExistsError unless `force`)."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    fd = os.open(path, flags, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)


def main(args: argparse.Namespace) -> int:
    if args.passphrase:
        phrase = getpass.getpass("passphrase: ")
        if not phrase or phrase != getpass.getpass("again: "):
            print("error: empty passphrase, or the two differ", file=sys.stderr)
            return 2
        key = key_from_passphrase(phrase)
    else:
        key = secrets.token_bytes(32)
    try:
        write_key(Path(args.out), key, args.force)
    except FileExistsError:
        print(f"error: {args.out} exists (--force replaces it)", file=sys.stderr)
        return 2
    print(f"{args.out}: signing key written (mode 0600)")
    return 0
