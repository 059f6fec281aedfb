"""Reading rerun recordings back, for the tests that write them: not a test module."""

from __future__ import annotations


def read_rrd(path):
    """(entity, ((timeline, time), ...), component, value) for every non-null data cell."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        kinds = {f.name: (f.metadata or {}).get(b"rerun:kind") for f in batch.schema}
        index = sorted(n for n, k in kinds.items() if k == b"index")
        data = [n for n, k in kinds.items() if k == b"data"]
        for row in batch.to_pylist():
            times = tuple((name, row[name]) for name in index)
            rows.extend((chunk.entity_path, times, n, row[n]) for n in data if row[n] is not None)
    return rows


def cells(rows, entity, component):
    """The values of one component of one entity, in time order."""
    found = [(t, v) for e, t, c, v in rows if e == entity and c == component]
    return [v for _, v in sorted(found, key=lambda tv: tv[0])]


def blueprint_views(path):
    """(class, origin) of every view in the default blueprint saved in an .rrd file."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    views = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            names = set(batch.schema.names)
            if {"ViewBlueprint:class_identifier", "ViewBlueprint:space_origin"} <= names:
                kinds = batch.column("ViewBlueprint:class_identifier").to_pylist()
                origins = batch.column("ViewBlueprint:space_origin").to_pylist()
                views += [(k[0], o[0]) for k, o in zip(kinds, origins, strict=True) if k]
    return views
