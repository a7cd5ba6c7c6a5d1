"""The check of the JSON convention (railjax.io.json_units) that each command's tests apply."""

from railjax.io.json_units import number_paths, unit_key


def missing_units(doc: dict) -> list[str]:
    """Paths (``a.b.c``) of the numbers of ``doc`` that no key above them gives a unit."""
    paths = list(number_paths({k: v for k, v in doc.items() if k != "units"}))
    assert paths, "no numbers: nothing checked"
    return sorted({".".join(p) for p in paths if unit_key(p, doc["units"]) is None})
