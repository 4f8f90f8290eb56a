"""Argument types shared by the command line's subcommands: a bad value is one clear line.

Here the text becomes a number; whether the number is acceptable is the option's rule in
cosim.options, the same one the sweep config and the Python API apply.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from cosim.options import BadValue, Rule


def number(kind: type) -> Callable[[str], float | int]:
    """An argparse `type` that reads the text as a float or an int (no range check)."""

    def parse(text: str):
        try:
            return kind(text)
        except ValueError:
            what = "a whole number" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None

    parse.__name__ = kind.__name__  # argparse names the type in some messages
    return parse


def checked(rule: Rule) -> Callable[[str], object]:
    """An argparse `type` that reads the text as the rule's kind and checks the rule."""
    read = number(rule.kind)

    def parse(text: str):
        try:
            return rule.check(read(text))
        except BadValue as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = rule.kind.__name__
    return parse


positive_int = checked(Rule(int, minimum=1))  # a count of things, e.g. --workers
