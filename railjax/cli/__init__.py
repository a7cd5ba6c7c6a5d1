"""The ``railjax`` command line: one sub-command per public driver, mirroring the Python API.

Conventions: SI units unless the option name says otherwise (``--speed-kmh``); ``--json`` prints
exactly one JSON object on stdout while progress and logs go to stderr; bad arguments end with a
one-line ``railjax: error: ...`` message and exit status 2, and so does a job too large for the
machine (:mod:`railjax.common.resources`; ``--max-memory-gb`` sets the memory limit), before any
work.
"""

from __future__ import annotations

import importlib
import os
import sys

from railjax.cli.common import ArgumentParser, CliError, cluster_spec, emit_error
from railjax.common.errors import ConfigError

# Sub-command -> module exposing ``add_parser(subparsers)``; each parser sets ``run``.
COMMANDS = {
    "track": "railjax.cli.track",
    "modes": "railjax.cli.modes",
    "simulate": "railjax.cli.simulate",
    "paper": "railjax.cli.paper",
    "tune": "railjax.cli.tune",
    "identify": "railjax.cli.identify",
    "geometry": "railjax.cli.geometry",
    "stability": "railjax.cli.stability",
}


def build_parser() -> ArgumentParser:
    """The full argument parser (sub-commands whose module is missing are skipped)."""
    from railjax import __version__

    parser = ArgumentParser(prog="railjax", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    sub.required = True
    for module in COMMANDS.values():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                continue
            raise
        mod.add_parser(sub)
    for command in sub.choices.values():
        command.add_argument(
            "--no-cache",
            action="store_true",
            help="do not use the compilation cache (default: compiled programs are kept in "
            "$XDG_CACHE_HOME/railjax/xla or ~/.cache/railjax/xla, or in $RAILJAX_CACHE_DIR; "
            "RAILJAX_NO_CACHE=1 turns it off too)",
        )
        command.add_argument(
            "--compile-mode",
            choices=("optimized", "fast"),
            default=None,
            help="'fast' compiles in about 0.6x the time and runs about 2.4x slower: for short "
            "runs (default: $RAILJAX_COMPILE_MODE, else optimized)",
        )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``railjax`` executable.

    SIGINT and SIGTERM end a command with status 130 and 143, never with a half-written file
    (:mod:`railjax.cli.signals`). Called with ``argv`` (in-process), it returns the exit status
    and the caller's signal handlers are restored. Called without (the process's own command
    line), it ends the process itself once the exit handlers have run (:func:`_end_process`).
    """
    if argv is not None:
        return _run(argv)
    try:
        code = _run(None)
    except SystemExit as exc:  # argparse's --help, --version and usage errors
        code = exc.code
    _end_process(code)


def _end_process(code) -> None:
    """Flush, run the exit handlers, then ``os._exit``: skip the interpreter's teardown.

    The teardown resets every signal handler to its default before it ends, so a SIGTERM in
    its last moments killed the process with no message (status -15 to a parent, seen once in
    60 interrupted runs); and it destroys XLA's C++ state under live threads (see
    :mod:`railjax.cli.signals`). Until ``os._exit`` the handlers stay installed: a signal here
    still ends the process as 128 + signum, after any file being written is whole.
    """
    import atexit
    import threading

    if code is None:
        code = 0
    elif not isinstance(code, int):  # sys.exit("message"), as Python itself prints it
        print(code, file=sys.stderr)
        code = 1
    for thread in threading.enumerate():  # what the teardown would wait for first
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()  # JAX's own (distributed shutdown, profiler) among them
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``| head``): nothing left to say
            pass
    os._exit(code)


def _run(argv: list[str] | None) -> int:
    from railjax.cli.signals import handle_signals

    # First, before JAX is imported (``import railjax.cli`` does not import it): a signal from
    # here on ends the process cleanly whatever the main thread is doing. The process's own
    # command line (argv None) keeps the handlers through the interpreter's teardown.
    with handle_signals(restore=argv is not None):
        parser = build_parser()
        args = parser.parse_args(argv)
        from railjax.common.resources import limits
        from railjax.runtime import configure, usable_cache_dir

        # The CLI owns its process: float64, and one XLA CPU device per core unless
        # RAILJAX_HOST_DEVICES says otherwise (sweeps split their batch over the devices); with
        # --distributed it joins the other processes, which only works before any computation.
        try:
            configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all",
                      distributed=cluster_spec(args),
                      cache_dir=False if args.no_cache else usable_cache_dir(),
                      compile_mode=args.compile_mode)  # fmt: skip
        except (CliError, ConfigError) as exc:
            return emit_error(str(exc))
        try:
            # The guard's limit for this command only, its hints in command-line options.
            with limits(max_memory_gb=getattr(args, "max_memory_gb", None), cli=True):
                return int(args.run(args) or 0)
        except CliError as exc:
            return emit_error(str(exc))
        except KeyboardInterrupt:  # only where no handler could be installed (not main thread)
            print("railjax: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
