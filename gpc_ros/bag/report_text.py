"""The text forms shared by the ``gpc-ros bag`` commands: numbers, Markdown tables, JSON.

It holds ``_fmt`` (a number as the tables print it, NaN as ``-``), ``markdown_table`` (a
GitHub-flavoured table) and ``json_text`` (strict JSON, NaN as ``null``), used by ``bag report``,
``bag compare`` and ``bag info``. It may import NumPy and the standard library only.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return '-' if math.isnan(value) else f'{value:.4g}'
    return str(value)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table (``|`` in cells escaped)."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for row in rows:
        cells = [_fmt(v).replace('|', '\\|').replace('\n', ' ') for v in row]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def json_text(document: Any) -> str:
    """JSON with NaN as ``null`` (strict JSON)."""

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, Mapping):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        if isinstance(value, np.generic):
            return clean(value.item())
        return value

    return json.dumps(clean(document), indent=2, allow_nan=False)
