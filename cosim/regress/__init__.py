"""Regression tests on FMU outputs: suites of cases, committed references, a strict comparator.

`suite` reads suite files into cases (`cases`: closed loops, and any FMU from inputs), and
`crosscheck` finds the model folders of an FMI cross-check tree; `inputs` says how an input
table is applied and `replay` runs any FMU from one; `reference` reads and writes the
cross-check layout, `compare` judges a result against a reference, `runner` runs cases and
refreshes references, `report` writes the table, `atomic` writes files whole or not at all,
`pytest_cases` turns cases into pytest tests, and `cli` is the `maglev-cosim regress` command.
"""
