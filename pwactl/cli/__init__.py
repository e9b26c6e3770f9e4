"""The ``pwactl`` command: a thin click group; one module per subcommand."""

import os
import sys

# Before numpy loads: one OpenBLAS thread unless the environment asks for more (the
# command's matrices are small; pool threads only spin beside the worker processes).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click  # noqa: E402

from pwactl import __version__  # noqa: E402
from pwactl.errors import exit_code  # noqa: E402


class _Group(click.Group):
    """Maps pwactl's errors to exit codes (:data:`pwactl.errors.EXIT_CODES`) and click's usage
    errors to one line and exit 2; no tracebacks.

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

    def parse_args(self, ctx, args):
        try:
            return super().parse_args(ctx, args)
        except click.exceptions.NoArgsIsHelpError:  # bare `pwactl`: the help, as click does
            raise
        except click.UsageError as exc:  # an option of pwactl itself
            _usage_line(ctx, exc)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except click.UsageError as exc:  # a bad option or argument: one line, as for a spec
            _usage_line(ctx, exc)
        except KeyboardInterrupt:
            # Ctrl-C outside a run that checkpoints (synth and resume exit 75 there): not the
            # 1 of a failed check or a solver, but the shell's 128 + SIGINT
            click.echo("pwactl: interrupted (Ctrl-C); nothing was written", err=True)
            ctx.exit(EXIT_CTRL_C)
        except Exception as exc:
            mapped = exit_code(exc)
            if mapped is None:
                raise
            click.echo(f"pwactl: {mapped[1]}{exc}", err=True)
            ctx.exit(mapped[0])


#: Exit status of a command stopped by Ctrl-C outside a checkpointed run (128 + SIGINT).
EXIT_CTRL_C = 130


def _usage_line(ctx, exc):
    where = exc.ctx.command_path if exc.ctx is not None else ctx.command_path
    click.echo(f"pwactl: error: {exc.format_message()} (see '{where} --help')", err=True)
    ctx.exit(exc.exit_code)


#: One module per subcommand, each exposing ``command`` (a click.Command) of that name.
_COMMANDS = ("check", "verify", "simulate", "eval", "synth", "resume", "inspect", "export", "mpqp")


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="pwactl")
def main():
    """Explicit minimum-time controllers for piecewise-affine systems."""


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
