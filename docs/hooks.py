"""MkDocs hook: put the docstring of ``TerrainUnicycleEnv`` into ``env.md``.

Registered in ``mkdocs.yml`` (``hooks: [docs/hooks.py]``). The line ``<!-- env-docstring -->``
is replaced by ``inspect.getdoc(tradyn_env.env.TerrainUnicycleEnv)`` converted to markdown:
``## X`` sections become ``### X`` headings, a trailing ``::`` becomes ``:`` (the indented block
after it stays a code block), and the ``>>>`` example goes into a python code block.
"""

from __future__ import annotations

import inspect

MARKER = "<!-- env-docstring -->"


def docstring_markdown(doc: str) -> str:
    """The env docstring as markdown (see the module docstring)."""
    out: list[str] = []
    in_example = False
    for line in doc.splitlines():
        starts_example = line.startswith(">>>")
        if starts_example and not in_example:
            out.append("```python")
            in_example = True
        elif in_example and not line.strip():
            out.append("```")
            in_example = False
        if line.startswith("## "):
            line = "#" + line
        elif not in_example and line.endswith("::"):
            line = line[:-1]
        out.append(line)
    if in_example:
        out.append("```")
    return "\n".join(out)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER not in markdown:
        return markdown
    from tradyn_env.env import TerrainUnicycleEnv

    doc = inspect.getdoc(TerrainUnicycleEnv)
    if not doc:
        raise ValueError("TerrainUnicycleEnv has no docstring to put into the environment reference")
    lines = markdown.splitlines()
    if sum(line.strip() == MARKER for line in lines) != 1:
        raise ValueError(f"{page.file.src_path} must hold {MARKER} exactly once, on its own line")
    return "\n".join(docstring_markdown(doc) if line.strip() == MARKER else line for line in lines) + "\n"
