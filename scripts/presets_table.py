"""Write docs/presets.md: every field in which a shipped preset differs from the base
configuration (the per-step preset, ``Config()``). ``python scripts/presets_table.py``
rewrites it; tests/test_config.py checks that it is up to date."""

from __future__ import annotations

import sys
from pathlib import Path

from platoonlc.config import BASE_PRESET, PRESETS, preset_config

DOC = Path(__file__).resolve().parent.parent / "docs" / "presets.md"

HEADER = """# The presets, field by field

Each preset is a TOML file of `src/platoonlc/presets/` over the base configuration, the
`per-step` preset (`Config()`); `platoonlc config --preset NAME` prints all of its fields.
This table lists every field in which a preset differs from the base (written by
`python scripts/presets_table.py`; the tests check that it is current). Why each one is
set as it is: the comments of the TOML files and docs/deviations.md.
"""


def _fmt(value) -> str:
    return "inf" if value == float("inf") else repr(value).replace("'", '"')


def table() -> str:
    base = preset_config(BASE_PRESET).to_dict()
    others = [p for p in PRESETS if p != BASE_PRESET]
    confs = {p: preset_config(p).to_dict() for p in others}
    rows = []
    for section, fields in base.items():
        for name, value in fields.items():
            if any(confs[p][section][name] != value for p in others):
                cells = [_fmt(confs[p][section][name]) if confs[p][section][name] != value
                         else "" for p in others]
                rows.append(f"| `{section}.{name}` | {_fmt(value)} | " + " | ".join(cells)
                            + " |")
    head = (f"| field | {BASE_PRESET} (base) | " + " | ".join(others) + " |\n"
            + "|---" * (2 + len(others)) + "|\n")
    return HEADER + "\n" + head + "\n".join(rows) + "\n"


if __name__ == "__main__":
    DOC.write_text(table(), encoding="utf-8")
    sys.stdout.write(f"wrote {DOC}\n")
