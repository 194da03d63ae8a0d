"""Edits of a bundle's manifest for the tests of its verification: a field removed or given another value."""

DELETE = object()  # the value that removes the field


def edit_manifest(m: dict, key: str, value) -> dict:
    """Set (or with DELETE remove) the field at `key`, a dotted path ('agents.0.observation', 'network.hidden')."""
    *parents, last = key.split(".")
    d = m
    for k in parents:
        d = d[int(k)] if isinstance(d, list) else d[k]
    name = int(last) if isinstance(d, list) else last
    if value is DELETE:
        del d[name]
    else:
        d[name] = value
    return m
