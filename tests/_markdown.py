"""Markdown tables of a report, parsed for the report tests: ``from _markdown import md_tables``
(pytest puts ``tests/`` on the path)."""


def md_tables(text: str) -> list[list[list[str]]]:
    """The Markdown tables of a document, as rows of cells (header included, separator dropped)."""
    tables, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= set("-:") for c in cells):
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    if current:
        tables.append(current)
    return tables
