"""``tcu-diag``: the workshop tester for the TCU (UDS on udsoncan over ISO-TP, any python-can bus)."""
