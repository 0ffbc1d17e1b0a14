"""``swingfree recover DIR``: turn the journal of an interrupted flight into a ``flight.parquet`` marked recovered."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.errors import LogError
from app.recording.journal import JOURNAL_FILE, JournalState, journal_state, pending_journals
from app.recording.library import recover_folder

NAME = "recover"
HELP = "recover interrupted flights (a flight folder, or every interrupted flight in a library folder)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dirs", nargs="+", metavar="DIR", help="flight folder, or a flight library folder")
    p.add_argument("--no-report", action="store_true", help="write flight.parquet and metrics.json only")


def run(args: argparse.Namespace) -> int:
    folders: list[Path] = []
    for d in map(Path, args.dirs):
        if not d.is_dir():
            raise LogError(f"{d}: no such folder")
        if (d / JOURNAL_FILE).exists():
            folders.append(d)
        else:
            found = pending_journals(d)
            if not found:
                if (d / "flight.parquet").exists():
                    print(f"{d}: nothing to recover (the flight finished normally)")
                    continue
                raise LogError(f"{d}: no flight journal here or in its subfolders")
            live = [f for f in found if journal_state(f) is JournalState.LIVE]
            for f in live:
                print(f"{f}: still being recorded; left alone")
            folders += [f for f in found if f not in live]
    for folder in folders:
        print(recover_folder(folder, report=not args.no_report))
    return 0
