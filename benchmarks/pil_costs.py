"""Each exported estimator's cost on the Arduino Uno, measured by ``upright pil`` itself: the
hobby robot (``upright init --robot hobby``) designed at 100, 200 and 500 Hz, its sketch built
for the Uno and run on the simulated ATmega328P for 2 s of its loop; the cycles of
``up_step()`` and of the whole loop iteration, the flash and SRAM, and whether it fits.

    python benchmarks/pil_costs.py [--out benchmarks/results/pil_costs.json]

docs/robot.md's estimator-cost table is generated from the JSON it writes (and the copy in
the package, src/upright/pil/costs.json, is what ``export`` warns from)
(``tests/doc_tables.py: pil_cost_table``; ``tests/test_pil.py`` checks it is the page's)."""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RATES = (100.0, 200.0, 500.0)
ESTIMATORS = ("kalman", "steady_kalman", "tilt_kalman")
SECONDS = 2.0


def main() -> None:
    from upright.app.template import config_template
    from upright.config import parse_config
    from upright.pil.run import run_pil

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path,
                        default=ROOT / "benchmarks" / "results" / "pil_costs.json")
    args = parser.parse_args()
    rows = []
    for estimator in ESTIMATORS:
        for rate in RATES:
            data = tomllib.loads(config_template("hobby"))
            data["scenario"]["rate"] = rate
            if rate < 2 * data["sensors"]["imu"]["bandwidth"]:  # the DLPF under Nyquist
                data["sensors"]["imu"]["bandwidth"] = 44.0
            config = parse_config(data, source=f"hobby at {rate:g} Hz")
            with tempfile.TemporaryDirectory() as scratch:
                run = run_pil(config, Path(scratch), estimator=estimator, duration=SECONDS,
                              compare=False)
            step, loop = run.cycles("step"), run.cycles("loop")
            rows.append({
                "estimator": estimator, "rate_hz": rate, "period_cycles": run.period_cycles,
                "step_median": step["median"], "step_max": step["max"],
                "loop_median": loop["median"], "loop_max": loop["max"],
                "loop_percent": loop["percent"], "step_percent": step["percent"],
                "flash": run.firmware.flash, "sram": run.firmware.sram,
                "stack_headroom": run.stack_headroom, "late": run.late,
                "crashed": run.crashed_at is not None, "fell": run.fell_at is not None,
                "fits": run.fits and run.fell_at is None})
            print(json.dumps(rows[-1]), flush=True)
    result = {"board": "uno", "seconds": SECONDS, "rows": rows,
              "measured": time.strftime("%Y-%m-%d")}
    text = json.dumps(result, indent=2) + "\n"
    args.out.write_text(text)
    # the copy `upright export --target arduino` reads to say whether the loop will fit
    (ROOT / "src" / "upright" / "pil" / "costs.json").write_text(text)


if __name__ == "__main__":
    main()
