"""``recepfl inspect FILE.h5``."""

import click

from .. import store
from .options import emit_json, json_option, stage


@click.command(name="inspect")
@click.argument("path", type=click.Path(dir_okay=False))
@json_option
@stage
def command(path, as_json):
    """What a recepfl HDF5 file holds: kind, provenance, summary, datasets (or a controller.json of
    recepfl export: its case, loop, gains, prediction and source, checked)."""
    if str(path).endswith(".json"):
        import json

        from ..realtime.document import describe, load

        if as_json:
            load(path)  # checked before it is shown
            emit_json(json.loads(open(path).read()))
            return
        for line in describe(path):
            click.echo(line)
        return
    if as_json:
        data = store.read(path)
        emit_json({"path": str(data.path), "kind": data.kind, "attrs": data.attrs,
                   "datasets": {k: list(v.shape) for k, v in data.datasets.items()}})
        return
    for line in store.describe(path):
        click.echo(line)
