"""Regression tests on FMU outputs: committed references, a strict comparator, `regress`.

`cases` is the case table, `reference` reads and writes the FMI cross-check layout, `compare`
judges a result against a reference, `runner` runs cases and refreshes references, `report`
writes the Markdown report, `atomic` writes those files whole or not at all, and `cli` the
`maglev-cosim regress` command.
"""
