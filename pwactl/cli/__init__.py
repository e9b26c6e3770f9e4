"""The ``pwactl`` command: a thin click group; one module per subcommand."""

import os
import sys

# Before numpy and scipy load (``import pwactl`` loads numpy): one OpenBLAS thread unless the
# environment asks for more.  The command's matrices are small, and OpenBLAS pool threads
# spin after calls (in `pwactl synth`, about 0.15 s of CPU while the spec was loaded, taken
# from the starting workers).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click  # noqa: E402

from pwactl import __version__  # noqa: E402
from pwactl.errors import PwactlError, SolverError


class _Group(click.Group):
    """Maps pwactl's errors to exit codes: bad input 2, runtime failure 1. No tracebacks.

    Subcommands are imported when they are looked up (``list_commands`` names them all,
    ``get_command`` imports one): ``pwactl synth`` does not pay for the imports of
    ``mpqp`` or ``simulate``, and can start its worker processes sooner."""

    def list_commands(self, ctx):
        return sorted(_COMMANDS)

    def get_command(self, ctx, name):
        if name not in _COMMANDS:
            return None
        from importlib import import_module

        return import_module(f"pwactl.cli.{name}").command

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except PwactlError as exc:
            click.echo(f"pwactl: error: {exc}", err=True)
            ctx.exit(2)
        except SolverError as exc:
            click.echo(f"pwactl: solver failure: {exc}", err=True)
            ctx.exit(1)


#: One module per subcommand, each exposing ``command`` (a click.Command) of that name.
_COMMANDS = ("check", "verify", "simulate", "eval", "synth", "resume", "inspect", "export", "mpqp")


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="pwactl")
def main():
    """Explicit minimum-time controllers for piecewise-affine systems."""


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
