"""The library's error kinds and the ``coulomb`` command's exit codes (docs/errors.md).

Two families, told apart by their exit code:

- `UserError` (exit 2): the input cannot be used -- a scenario file, a built-in name, a ``--set``
  override, a command-line argument, an output folder that already holds results. Nothing is run
  and nothing is written; the message names the key path (or argument) and the rule it breaks.
- `RunFault` (exit 3): the input was valid but the run could not go on -- a collision, an escape,
  the reduced model's Euler-angle singularity, a non-finite state, an integrator that gave up, an
  exception in the user's controller. The results up to the fault are kept (``fault.dataset``)
  and the fault is recorded in them.

A third, `CampaignStalled` (exit 4): a Monte Carlo campaign stopped because no batch finished
within its watchdog's limit (docs/errors.md#hung-campaign); the batches computed so far are in
the store and ``--resume`` completes it.

Exit code 1 is left to real bugs (an unexpected exception, shown with its traceback) and 130 to an
interrupt (Ctrl-C), as in POSIX shells.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

EXIT_OK = 0
EXIT_INTERNAL_ERROR = 1
EXIT_USER_ERROR = 2
EXIT_RUN_FAULT = 3
EXIT_CAMPAIGN_STALLED = 4
EXIT_INTERRUPTED = 130


class CoulombError(Exception):
    """Base of the errors the library reports to its users (never a bug)."""

    exit_code = EXIT_INTERNAL_ERROR


class UserError(CoulombError):
    """An error in the user's input: reported in one line, exit code 2, nothing written."""

    exit_code = EXIT_USER_ERROR


class OutputExistsError(UserError):
    """The output folder already holds results and overwriting was not asked for (``--force``)."""


class PluginError(UserError):
    """A plugin that cannot be imported: a ``--plugin`` file that is missing, has a syntax error
    or raises, or an installed entry point that fails (`coulomb_formation.control.plugins`)."""


class CampaignError(UserError, ValueError):
    """A campaign that cannot run as asked: a store made by another campaign, a store that
    exists without ``--resume`` (or is missing), fewer than one run."""


class ControllerError(CoulombError):
    """The user's control law raised an exception (while JAX traced it, or in a callback).

    Raised inside the library and turned into a `RunFault` of kind ``controller_error`` by
    `coulomb_formation.simulation.simulate`, with the results up to the failure kept.
    """

    exit_code = EXIT_RUN_FAULT


class RunFault(CoulombError):
    """A run that stopped before its end time; ``fault`` says why, ``dataset`` holds the results.

    ``fault`` is a `coulomb_formation.faults.Fault`; ``dataset`` the xarray Dataset up to the
    fault (the fault's sample included) or None where not even the initial sample exists.
    """

    exit_code = EXIT_RUN_FAULT

    def __init__(self, fault: Any, dataset: Any = None):
        super().__init__(fault.message)
        self.fault = fault
        self.dataset = dataset


class CampaignStalled(CoulombError):
    """A campaign whose batches stopped finishing: none finished within the watchdog's limit.

    Raised by `coulomb_formation.campaign.run_campaign` once the batches already computed are
    written, so ``resume=True`` completes the store. ``batch`` is the batch that has waited
    longest, ``waited_s`` how long, ``limit_s`` the limit. A compute thread stuck in compiled code
    cannot be stopped: it is left behind as a daemon thread (the ``coulomb`` command ends its
    process with os._exit; docs/errors.md#hung-campaign).
    """

    exit_code = EXIT_CAMPAIGN_STALLED

    def __init__(self, message: str, *, batch: int, waited_s: float, limit_s: float):
        super().__init__(message)
        self.batch = batch
        self.waited_s = waited_s
        self.limit_s = limit_s


def closest(word: str, known: Iterable[str]) -> str | None:
    """The closest of ``known`` to ``word`` (difflib ratio >= 0.6), else None."""
    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return close[0] if close else None


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """`` did you mean 'x'?`` for the closest of ``known`` (`closest`), else ``''``."""
    close = closest(word, known)
    return f"; did you mean {close!r}?" if close else ""


def unknown_name(what: str, name: str, known: Iterable[str]) -> str:
    """``unknown WHAT 'name'; did you mean 'x'? known WHATs: a, b`` (one line)."""
    known = sorted(known)
    return f"unknown {what} {name!r}{did_you_mean(name, known)} (known: {', '.join(known)})"
