"""The ``recepfl`` command: a thin click group over the library.

Each stage's command lives in its own module ``recepfl.cli.<stage>`` exposing ``command``; the
group imports a module only when its command runs (``recepfl --help`` stays light).
Conventions (DESIGN.md): ``recepfl <stage> INPUT -o OUTPUT [options]``, ``--json`` prints a
machine-readable summary on stdout, exit 0 on success, 2 on a usage error, 1 on bad data with
one line ``error: …`` on stderr (``--debug`` shows the traceback).
"""

from __future__ import annotations

import importlib

import click

from .. import __version__

#: command name → (module, one-line help shown by ``recepfl --help``)
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("recepfl.cli.synth", "Virtual hammer test of a rig: UFF58 and CSV files."),
    "import": ("recepfl.cli.import_", "Hammer-test data (UFF58, CSV, time histories) to frf.h5."),
    "fit": ("recepfl.cli.fit", "Rational-fraction-polynomial modal fit: frf.h5 to modal.h5."),
    "sweep": ("recepfl.cli.sweep", "Describing-function receptances over amplitude: sweep.h5."),
    "zerodyn": ("recepfl.cli.zerodyn", "Zero-dynamics poles over amplitude and a stability verdict."),
    "simulate": ("recepfl.cli.simulate", "Closed-loop simulation of the gap rig with the controller."),
    "identify": ("recepfl.cli.identify", "Gap, k2 and eps from stepped-sine tests: nl.h5 and a TOML snippet."),
    "robust": ("recepfl.cli.robust", "How sure is the verdict: fit, zero dynamics, closed loop over plausible tests."),
    "export": ("recepfl.cli.export", "The controller for a real-time target: JSON, C99 and MATLAB files."),
    "report": ("recepfl.cli.report", "Figures, tables and index.html from the stage files."),
    "inspect": ("recepfl.cli.inspect", "What a recepfl HDF5 file holds, in a few lines."),
}


class LazyGroup(click.Group):
    """A group whose commands are imported on first use."""

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module_name, short = COMMANDS[name]
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            return _not_yet(name, short)
        return module.command


def _not_yet(name: str, short: str) -> click.Command:
    @click.command(name=name, help=f"{short} (not implemented yet)", short_help=f"{short} (not yet)",
                   context_settings={"ignore_unknown_options": True})
    @click.argument("args", nargs=-1, type=click.UNPROCESSED)
    def placeholder(args):
        click.echo(f"error: recepfl {name} is not implemented yet", err=True)
        raise SystemExit(1)

    return placeholder


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="recepfl")
def main():
    """recepfl — active vibration control by the method of receptances.

    From measured hammer-test FRFs to a provably stable feedback-linearising controller,
    without an M, C, K model. The pipeline:

    \b
      import → frf.h5 → fit → modal.h5 → sweep → sweep.h5 → zerodyn → zerodyn.h5
                              modal.h5 → simulate → sim.h5 → report → report/
    """
