"""``upright design CONFIG --require``: LQR weights that meet minimum margins on the loops the
robot runs (:func:`upright.robust.require.meet`), printed before and after, and with ``--out``
the config with them, its comments and layout kept (tomlkit)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from upright._json import dumps as strict_json
from upright._outputs import staged_file
from upright.app.parser import EXIT_FAILED, EXIT_OK
from upright.config.build import DesignConfig, parse_config
from upright.errors import ConfigError

__all__ = ["require_command", "with_weights"]


def with_weights(text: str, Q: Any, R: Any) -> str:
    """The config ``text`` with its [lqr] Q and R (diagonals) set, every other line as it was."""
    import tomlkit

    document = tomlkit.parse(text)
    if "lqr" not in document:
        document["lqr"] = tomlkit.table()
    table: Any = document["lqr"]
    table["Q"] = [_digits(v) for v in np.diag(Q)]
    R_diag = [_digits(v) for v in np.diag(R)]
    table["R"] = R_diag[0] if len(R_diag) == 1 else R_diag
    return tomlkit.dumps(document)


def _digits(value: float) -> float:
    """Six significant digits when that is the value (what ``meet`` judged), else all of
    them: the weights written are the weights whose margins were reported."""
    short = float(f"{value:.6g}")
    return short if short == float(value) else float(value)


def _row(m: dict[str, Any]) -> list[str]:
    if "slowest_pole" in m:
        return [f"slowest pole {m['slowest_pole']:.3g} 1/s", "", "", ""]
    if not m["stable"]:
        return ["unstable", "", "", ""]
    up = "∞" if m["gain_up"] is None else f"{m['gain_up']:.3g}"
    return [f"{m['gain_down']:.3g}", up, f"{m['phase_deg']:.3g}°",
            f"{m['delay_periods']:.3g} periods"]


def require_command(args: argparse.Namespace, config: DesignConfig, log: Any) -> int:
    """Search, print (or --json), write --out; exit 1 when the requirement is not met."""
    from upright.robust.require import Requirement, meet

    requirement = Requirement(gain=args.min_gain, phase=args.min_phase, delay=args.min_delay)
    out = None if args.out is None else Path(args.out)
    if out is not None and out.exists() and not args.force:
        raise ConfigError(f"--out {out}: exists; give --force to overwrite it")
    if out is not None and args.config is None:
        raise ConfigError("--out: writes the config given with its weights changed; give a "
                          "CONFIG")
    tuned = meet(config, requirement=requirement)
    log.detail(f"{tuned.evaluations} designs tried")
    written = None
    if out is not None and tuned.met:
        text = with_weights(Path(args.config).read_text(), tuned.Q, tuned.R)
        import tomllib

        parse_config(tomllib.loads(text), source=str(out))  # a config upright takes as it is
        with staged_file(out) as temporary:
            temporary.write_text(text)
        written = str(out)
    if args.json:
        print(strict_json({**tuned.as_dict(), "requirement": vars(requirement),
                           "written": written}))
    else:
        console = Console()
        table = Table(title=f"Margins against the requirement (gain ≤ {1 / requirement.gain:.3g}"
                            f" and ≥ {requirement.gain:.3g}, phase ≥ {requirement.phase:.3g}°,"
                            f" delay ≥ {requirement.delay:.3g} periods)", title_justify="left")
        for column in ("loop", "", "gain down", "gain up", "phase", "delay"):
            table.add_column(column)
        for name in tuned.after:
            if name in tuned.before:
                table.add_row(name, "config's", *_row(tuned.before[name]["margins"]))
            table.add_row("" if name in tuned.before else name, "found",
                          *_row(tuned.after[name]["margins"]))
        console.print(table)
        q = ", ".join(f"{v:.4g}" for v in np.diag(tuned.Q))
        r = ", ".join(f"{v:.4g}" for v in np.diag(tuned.R))
        if tuned.met:
            console.print(f"met: [lqr] Q = [{q}], R = {r}"
                          + (f" (written to {written})" if written else ""), markup=False)
        else:
            console.print(f"not met: {tuned.why}", style="bold red", markup=False)
    return EXIT_OK if tuned.met else EXIT_FAILED
