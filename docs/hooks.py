"""mkdocs hooks: the command-line reference generated from flexsim's own parser, and the
changelog read from the repository's CHANGELOG.md (one source for each)."""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _cli_reference():
    from flexsim.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    lines = ["Generated from `flexsim`'s parser at build time: what `flexsim COMMAND --help` prints.", ""]
    for name, p in sub.choices.items():
        lines += [f"## `flexsim {name}`", "", "```text", p.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def on_page_markdown(markdown, page, config, files):
    if "<!-- cli-reference -->" in markdown:
        markdown = markdown.replace("<!-- cli-reference -->", _cli_reference())
    if "<!-- changelog -->" in markdown:
        markdown = markdown.replace("<!-- changelog -->", (ROOT / "CHANGELOG.md").read_text().split("\n", 1)[1])
    return markdown
