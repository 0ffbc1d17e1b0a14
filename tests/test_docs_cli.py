"""Every ``swingfree`` command that README.md and docs/*.md show exists and takes the flags they show.

Checked in-process against the parser of ``app.cli.build_parser``: the subcommand must exist and every
``--flag`` must be one its parser defines, by its full name (argparse itself would take an abbreviation).
A command line of a shell code block must also parse as a whole (``parse_args``, which rejects what it does
not know), with its placeholders (``<flight>``, ``FILE``, ``FLIGHT_DIR``, ``...``) filled in.

Where the commands are found:

- fenced code blocks in a shell language (none, sh, bash, shell, console): every command whose first word is
  ``swingfree`` (or ``.venv/bin/swingfree``), after joining ``\\`` continuations, dropping ``#`` comments,
  ``VAR=value`` prefixes and redirections, and splitting at ``|``, ``||``, ``&&``, ``;`` and ``&``;
- other fenced blocks (json5, toml, ...): ``swingfree SUBCOMMAND ...`` anywhere in a line (in a comment,
  say), its flags only;
- inline code spans outside code blocks that start with ``swingfree `` or with a subcommand and a space
  (``fly --from-sweep DIR``), their flags only: a span may be a synopsis (``[--json]``, ``sim\\|zenoh``).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import re
import shlex
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from app.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: The pages the README sends each audience to (issue 28).
PAGES = ("operator", "batch", "lab", "autopilot", "replay")

SHELL_LANGUAGES = {"", "sh", "bash", "shell", "console", "zsh"}
FENCE = re.compile(r"^\s*(`{3,}|~{3,})\s*([\w+-]*)")
ANGLE_PLACEHOLDER = re.compile(r"<[A-Za-z][^<>\n]*>")
WORD_PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]*(\.\.\.)?|\.\.\.")
FLAG = re.compile(r"(?<![\w-])--[a-z0-9][a-z0-9-]*")
SPAN = re.compile(r"(`+)(?!`)(.+?)(?<!`)\1(?!`)", re.DOTALL)
SWINGFREE_IN_TEXT = re.compile(r"(?:^|(?<=[\s/]))swingfree\s+([a-z][a-z0-9-]*)(.*)")
SPAN_COMMAND = re.compile(r"(?:\S*/)?swingfree\s+(.*)", re.DOTALL)


@dataclass(frozen=True)
class Shown:
    """A command a page shows: where, the words after ``swingfree``, and whether it is a whole command
    line (parse it all) or a synopsis (check the subcommand and its flags)."""

    where: str
    words: tuple[str, ...]
    whole: bool


@functools.cache
def parser() -> argparse.ArgumentParser:
    return build_parser()


@functools.cache
def subcommands() -> dict[str, argparse.ArgumentParser]:
    for action in parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("app.cli.build_parser() has no subcommands")


# ---- finding the commands ---------------------------------------------------------------------------------


def split_markdown(text: str) -> tuple[list[tuple[int, str, list[str]]], list[str]]:
    """The fenced code blocks of ``text`` as (line number of the first body line, language, body lines),
    and the lines of ``text`` with those of the blocks blanked (the prose)."""
    lines = text.splitlines()
    blocks: list[tuple[int, str, list[str]]] = []
    prose: list[str] = []
    i = 0
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if opening is None:
            prose.append(lines[i])
            i += 1
            continue
        fence, language = opening.group(1), opening.group(2).lower()
        closing = re.compile(rf"^\s*{re.escape(fence[0])}{{{len(fence)},}}\s*$")
        body: list[str] = []
        prose.append("")
        i += 1
        while i < len(lines) and not closing.match(lines[i]):
            body.append(lines[i])
            prose.append("")
            i += 1
        blocks.append((len(prose) - len(body) + 1, language, body))
        if i < len(lines):
            prose.append("")
            i += 1
    return blocks, prose


def logical_lines(body: list[str], first: int) -> Iterator[tuple[int, str]]:
    """The lines of a shell block with ``\\`` continuations joined, each with its first line's number."""
    pending, start = "", first
    for number, line in enumerate(body, first):
        if not pending:
            start = number
        stripped = line.rstrip()
        if stripped.endswith("\\"):
            pending += stripped[:-1] + " "
            continue
        yield start, pending + line
        pending = ""
    if pending:
        yield start, pending


def shell_words(line: str) -> list[str]:
    """``line`` split as a shell splits it: quotes removed, ``#`` comments dropped, and the operators
    (``|``, ``&&``, ``;``, ``>`` ...) words of their own; ``<placeholder>`` becomes ``PLACEHOLDER``."""
    lexer = shlex.shlex(ANGLE_PLACEHOLDER.sub("PLACEHOLDER", line), posix=True, punctuation_chars="|&;<>")
    lexer.whitespace_split = True
    return list(lexer)


def command_of(segment: list[str]) -> tuple[str, ...] | None:
    """The arguments after ``swingfree`` of one simple command, or None when it is another program."""
    words = list(segment)
    while words and re.fullmatch(r"[A-Za-z_]\w*=.*", words[0]):  # VAR=value prefixes
        words.pop(0)
    if not words or words[0].rsplit("/", 1)[-1] != "swingfree":
        return None
    out: list[str] = []
    i = 1
    while i < len(words):
        word = words[i]
        if set(word) <= set("<>&") and set(word) & set("<>"):  # a redirection and its target
            i += 2
            continue
        if word.isdigit() and i + 1 < len(words) and words[i + 1].startswith((">", "<")):  # 2>file
            i += 1
            continue
        out.append(word)
        i += 1
    return tuple(out)


def shell_commands(line: str) -> list[tuple[str, ...]]:
    """The ``swingfree`` commands of one logical shell line."""
    found: list[tuple[str, ...]] = []
    segment: list[str] = []
    for word in [*shell_words(line), ";"]:
        if word and set(word) <= set("|&;"):
            command = command_of(segment)
            if command is not None:
                found.append(command)
            segment = []
        else:
            segment.append(word)
    return found


def synopsis(name: str, rest: str) -> tuple[str, ...]:
    return (name, *FLAG.findall(rest))


def span_words(rest: str) -> tuple[str, ...] | None:
    """The subcommand and flags of a span's text after ``swingfree``; its flags alone when it starts with
    one (``swingfree --help``); None for a placeholder (``swingfree ...``, ``swingfree CMD --help``)."""
    if rest.startswith("-"):
        return tuple(FLAG.findall(rest))
    name = re.match(r"[a-z][a-z0-9-]*", rest)
    if name is None:
        return None
    return synopsis(name.group(0), rest[name.end() :])


def shown_commands(text: str, label: str) -> list[Shown]:
    """Every command ``text`` (a markdown page called ``label``) shows, in page order per kind."""
    blocks, prose = split_markdown(text)
    shown: list[Shown] = []
    for first, language, body in blocks:
        if language in SHELL_LANGUAGES:
            for number, line in logical_lines(body, first):
                if "swingfree" not in line:
                    continue
                try:
                    commands = shell_commands(line)
                except ValueError as exc:  # an unbalanced quote
                    shown.append(Shown(f"{label}:{number}", (f"<unreadable line: {exc}>",), False))
                    continue
                shown += [Shown(f"{label}:{number}", words, True) for words in commands]
        else:
            for number, line in enumerate(body, first):
                for match in SWINGFREE_IN_TEXT.finditer(line):
                    if match.group(1) in subcommands():  # else prose: "swingfree reads ..."
                        shown.append(
                            Shown(f"{label}:{number}", synopsis(match.group(1), match.group(2)), False)
                        )
    # Inline code spans, paragraph by paragraph (a span never crosses a blank line).
    paragraph: list[tuple[int, str]] = []
    for number, line in [*enumerate(prose, 1), (len(prose) + 1, "")]:
        if line.strip():
            paragraph.append((number, line))
            continue
        if paragraph:
            shown += spans(paragraph, label)
        paragraph = []
    return shown


def spans(paragraph: list[tuple[int, str]], label: str) -> list[Shown]:
    """The commands of the inline code spans of one paragraph, given as (line number, line) pairs."""
    text = "\n".join(line for _, line in paragraph)
    found: list[Shown] = []
    for match in SPAN.finditer(text):
        content = " ".join(match.group(2).split())
        number = paragraph[text.count("\n", 0, match.start())][0]
        command = SPAN_COMMAND.fullmatch(content)
        if command is not None and content.split(" ", 1)[0].rsplit("/", 1)[-1] == "swingfree":
            words = span_words(command.group(1))
            if words is not None:
                found.append(Shown(f"{label}:{number}", words, False))
        elif " " in content and content.split(" ", 1)[0] in subcommands():
            name, rest = content.split(" ", 1)
            found.append(Shown(f"{label}:{number}", synopsis(name, rest), False))
    return found


# ---- checking them ----------------------------------------------------------------------------------------


def filled(sub: argparse.ArgumentParser, words: tuple[str, ...]) -> list[str]:
    """``words`` with each placeholder replaced by a value its option takes (a choice, a number, a word)."""
    out = [words[0]]
    action: argparse.Action | None = None
    for word in words[1:]:
        if word == "PLACEHOLDER" or WORD_PLACEHOLDER.fullmatch(word):
            if action is not None and action.choices:
                out.append(str(next(iter(action.choices))))
            elif action is not None and action.type in (int, float):
                out.append("1")
            else:
                out.append("x")
        else:
            out.append(word)
        action = sub._option_string_actions.get(word) if word.startswith("-") else None
    return out


def parse_error(words: list[str]) -> str | None:
    """What ``swingfree WORDS`` says on stderr when its parser rejects them, or None."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser().parse_args(words)
    except SystemExit as exc:
        if exc.code:
            return err.getvalue().strip() or f"exit status {exc.code}"
    return None


def flag_names(words: tuple[str, ...]) -> list[str]:
    return [word.split("=", 1)[0] for word in words if word.startswith("--") and len(word) > 2]


def problems(words: tuple[str, ...], whole: bool) -> list[str]:
    """What is wrong with ``swingfree WORDS``: an unknown subcommand, a flag its parser does not define
    (exactly, not as an abbreviation), or for a whole command line, arguments ``parse_args`` rejects."""
    if not words:
        return ["no subcommand"]
    if words[0].startswith("-"):  # swingfree --help: the top-level parser's own options
        found = [
            f"no flag {word}" for word in flag_names(words) if word not in parser()._option_string_actions
        ]
        message = parse_error(list(words)) if whole and not found else None
        return found if message is None else [message]
    sub = subcommands().get(words[0])
    if sub is None:
        return [f"unknown subcommand {words[0]!r}"]
    found = [
        f"{words[0]}: no flag {flag}" for flag in flag_names(words) if flag not in sub._option_string_actions
    ]
    if whole and not found:
        message = parse_error(filled(sub, words))
        if message is not None:
            found.append(message)
    return found


def page_problems(path: Path) -> tuple[list[Shown], list[str]]:
    shown = shown_commands(path.read_text(encoding="utf-8"), path.relative_to(ROOT).as_posix())
    found = [
        f"{item.where}: swingfree {' '.join(item.words)}: {problem}"
        for item in shown
        for problem in problems(item.words, item.whole)
    ]
    return shown, found


# ---- the tests --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_command_a_page_shows_exists(path: Path) -> None:
    _, found = page_problems(path)
    assert found == []


def test_the_readme_tour_and_its_pages() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 150
    for page in PAGES:
        assert (ROOT / "docs" / f"{page}.md").is_file()
        assert f"(docs/{page}.md)" in readme
    shown, _ = page_problems(ROOT / "README.md")
    whole = {item.words[0] for item in shown if item.whole}
    assert {"serve", "tune", "fly", "mocap-sim"} <= whole
    every = [item for path in DOCS for item in page_problems(path)[0]]
    assert len([item for item in every if item.whole]) >= 40  # the extraction finds the commands


def test_checker_rejects_what_does_not_exist() -> None:
    assert problems(("fly", "--case", "1", "--out", "/tmp/c1"), whole=True) == []
    assert problems(("fly", "--no-such-flag"), whole=True) == ["fly: no flag --no-such-flag"]
    assert problems(("fly", "--no-such-flag"), whole=False) == ["fly: no flag --no-such-flag"]
    assert problems(("fly", "--dur", "5"), whole=True) == ["fly: no flag --dur"]  # argparse would take it
    assert problems(("flyy", "--case", "1"), whole=True) == ["unknown subcommand 'flyy'"]
    assert problems(("--help",), whole=True) == []
    assert problems((), whole=True) == ["no subcommand"]
    [message] = problems(("export", "FILE", "--format", "pdf"), whole=True)
    assert "invalid choice: 'pdf'" in message
    [message] = problems(("suggest", "FLIGHT"), whole=True)  # --out is required
    assert "--out" in message
    assert problems(("suggest", "FLIGHT", "--time-limit", "S", "--out", "DIR"), whole=True) == []


PAGE = """\
Intro.

```sh
.venv/bin/swingfree fly --case 1 \\
    --out /tmp/x   # a comment --not-a-flag
swingfree sweep --vary gains.k_px=1:6:6 --out sw1 && swingfree report sw1/<flight> --bogus | tee log
cd /tmp; SWINGFREE_DEBUG=1 swingfree mocap-sim --listen tcp/127.0.0.1:7447 &
swingfree replay FLIGHT_DIR --open-loop --json > out.json 2>&1
echo swingfree fly --ignored
```

```json5
// the station: swingfree serve --mocap zenoh --frobnicate; the vehicle reads "swingfree/quad1/cmd"
{ key: "swingfree/quad1/cmd" }
```

Run `swingfree export DIR --format mcap` or `fly --from-sweep DIR
--row 7`; not `swingfree` alone, nor `flights = "DIR"` or `report.html`.
Commands are shown as `swingfree ...`; `.venv/bin/swingfree --help` and `swingfree --helpp` are top level.
"""


def test_extraction_of_a_page() -> None:
    shown = shown_commands(PAGE, "page.md")
    assert [(item.where, item.words, item.whole) for item in shown] == [
        ("page.md:4", ("fly", "--case", "1", "--out", "/tmp/x"), True),
        ("page.md:6", ("sweep", "--vary", "gains.k_px=1:6:6", "--out", "sw1"), True),
        ("page.md:6", ("report", "sw1/PLACEHOLDER", "--bogus"), True),
        ("page.md:7", ("mocap-sim", "--listen", "tcp/127.0.0.1:7447"), True),
        ("page.md:8", ("replay", "FLIGHT_DIR", "--open-loop", "--json"), True),
        ("page.md:13", ("serve", "--mocap", "--frobnicate"), False),
        ("page.md:17", ("export", "--format"), False),
        ("page.md:17", ("fly", "--from-sweep", "--row"), False),
        ("page.md:18", ("flights",), False),
        ("page.md:19", ("--help",), False),
        ("page.md:19", ("--helpp",), False),
    ]
    found = [problem for item in shown for problem in problems(item.words, item.whole)]
    assert found == ["report: no flag --bogus", "serve: no flag --frobnicate", "no flag --helpp"]
