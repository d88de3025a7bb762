"""The parser of a sub-command, made the same way for every command."""

from __future__ import annotations

import argparse


def add_command(subparsers, name: str, *, help: str, epilog: str,  # noqa: A002
                description: str | None = None) -> argparse.ArgumentParser:
    """Add sub-command ``name``; its epilog (the examples) keeps its line breaks."""
    return subparsers.add_parser(name, help=help, description=description, epilog=epilog,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
