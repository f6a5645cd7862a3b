"""docs/DIAGNOSTICS.md's DTC table is the one the TCU uses (:data:`hevcan.diag.ids.DTCS`)."""

from __future__ import annotations

import re
from pathlib import Path

from hevcan.diag import ids

DOC = Path(__file__).resolve().parents[1] / "docs" / "DIAGNOSTICS.md"


def test_dtc_table_in_the_docs_matches_the_code() -> None:
    rows = re.findall(r"^\| ([PCBU][0-9A-F]{4}-[0-9A-F]{2}) \| 0x([0-9A-F]{6}) \| `(\w+)` \| (\d+) \| (yes|no) \|",
                      DOC.read_text(encoding="utf-8"), flags=re.M)
    documented = {(name, int(code, 16), key, int(confirm), warning == "yes") for name, code, key, confirm, warning in rows}
    actual = {(d.name, d.code, d.key, d.confirm_cycles, d.warning) for d in ids.DTCS}
    assert documented == actual


def test_sae_base_codes_are_the_j2012_ones() -> None:
    # SAE J2012: U0100–U02FF lost communication, U0400–U05FF invalid data received (docs §5 sources)
    sae = {"lost_ems": "U0100-87", "lost_mcu": "U0110-87", "lost_esc": "U0121-87", "lost_hcu": "U0293-87",
           "e2e_ems": "U0401-81", "e2e_esc": "U0415-81"}
    assert {k: ids.DTC_BY_KEY[k].name for k in sae} == sae
    for d in ids.DTCS:  # every other code is in a manufacturer-controlled range (U1xxx, P1xxx)
        if d.key not in sae:
            assert d.name[1] == "1", d.name
