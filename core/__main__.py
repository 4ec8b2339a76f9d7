"""Engine command line: run a study preset on the built-in demo part.

    python -m core run PRESET.toml [--out DIR] [--overwrite] [--samples Q] [--variants K]
                                   [--seed S] [--mode worst_case|statistical] [--allow-large]

Writes the results bundle (study.npz, summary.json, radii.csv) into DIR.
Exit codes: 0 success, 2 bad usage or bad input, 1 internal error, 130 / 143
interrupted (SIGINT / SIGTERM; nothing is written).
(The Blender command line, with mesh files, renders and the .blend, is
``pse_addon/cli.py``.)
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time

from . import StudyConfig, hinge_plate, run_study
from .reference.ccx_failures import failure_folder
from .runtime import interrupts
from .study.folders import check_output


class _Progress:
    """One line per phase: its name, then 25 % steps, then the elapsed time;
    a long phase (the zones) adds a detail line every few seconds."""

    def __init__(self, stream=sys.stdout, every=3.0):
        self.stream, self.phase, self.next, self.t0 = stream, None, 0, time.perf_counter()
        self.every, self.last_detail = every, 0.0

    def __call__(self, phase, fraction, detail=None):
        if phase != self.phase:
            self._finish()
            self.phase, self.next = phase, 25
            self.stream.write(f"  {phase:<12}")
            self.last_detail = time.perf_counter()
        if detail and time.perf_counter() - self.last_detail >= self.every:
            self.last_detail = time.perf_counter()
            self.stream.write(f"\n    {detail} ({time.perf_counter() - self.t0:.1f} s)")
        while fraction * 100 >= self.next and self.next <= 100:
            self.stream.write(f" {self.next:3d}%")
            self.next += 25
        self.stream.flush()

    def _finish(self):
        if self.phase is not None:
            self.stream.write(f"  ({time.perf_counter() - self.t0:.1f} s)\n")
            self.phase = None

    def close(self):
        self._finish()
        self.stream.flush()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m core", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a preset on the built-in demo part")
    run.add_argument("preset", help="study preset (TOML)")
    run.add_argument("--out", default="out/study", help="output folder (default: out/study)")
    run.add_argument("--overwrite", action="store_true", help="replace an earlier study in --out")
    run.add_argument("--allow-large", action="store_true", help="run a study above the size limits")
    run.add_argument("--samples", type=int, help="Q, variants analysed")
    run.add_argument("--variants", type=int, help="K, variants kept")
    run.add_argument("--seed", type=int, help="random seed")
    run.add_argument("--mode", choices=["worst_case", "statistical"], help="zone mode")
    run.add_argument("--reference", choices=["nominal", "best_fit", "locators", "restrained"],
                     help="deviation reference")
    run.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                     help="run the Monte Carlo's tiles on this Dask distributed scheduler (pip install distributed)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return 2 if exc.code else 0
    with interrupts.handled():
        return _run(args)


def _run(args) -> int:
    from .assembly import config as assembly_config
    preset, code = _guarded(lambda: assembly_config.load_preset(args.preset))
    if preset is None:
        return code
    if isinstance(preset, assembly_config.AssemblyConfig):
        return _run_assembly(args, preset)

    def work():
        cfg = StudyConfig.from_toml(args.preset, samples=args.samples, variants=args.variants,
                                    seed=args.seed, mode=args.mode, **{"reference.mode": args.reference,
                                                                       "compute.scheduler": args.scheduler})
        check_output(args.out, args.overwrite, inputs=(args.preset,))
        if cfg.compute.scheduler:
            from .analysis.cluster import client_for
            client_for(cfg.compute.scheduler)          # unreachable: exit 2 before any work
        part = hinge_plate()
        print(f"PSE Variation: '{cfg.name}' on the built-in {part.name} "
              f"({len(part.vertices)} vertices), Q = {cfg.sampling.samples}, K = {cfg.sampling.variants}")
        with _progress() as progress:
            result = run_study(cfg, part.vertices, part.faces, part.groups, progress=progress,
                               allow_large=args.allow_large, compliant={"failed": lambda: failure_folder(args.out)})
        return result, result.save(args.out, overwrite=args.overwrite)

    done, code = _guarded(work)
    if done is None:
        return code
    result, folder = done
    s = result.summary()
    y = s["yield"]
    r = s["zones"]["radius_mm"]
    print(f"radii {r['min']:.3f} .. {r['max']:.3f} mm (mean {r['mean']:.3f}); "
          f"part-level yield {100 * y['value']:.2f}% (95% CI {100 * y['ci95'][0]:.2f}-{100 * y['ci95'][1]:.2f}%)")
    if s["calibration"]:
        c = s["calibration"]
        print(f"calibrated to {c['target_yield']}: factor {c['factor']:.4f}; fresh check "
              f"{100 * c['check']['yield']:.2f}% (95% CI {100 * c['check']['ci95'][0]:.2f}-"
              f"{100 * c['check']['ci95'][1]:.2f}%)")
    for m in s["messages"]:
        print(f"note: {m}")
    print(f"wrote {folder}/study.npz, summary.json, radii.csv in {s['timings_s']['total']:.1f} s")
    return 0


def _guarded(work):
    """``(work(), None)``, or ``(None, exit code)`` once it is said why: bad input (2), or an interrupt
    (130 / 143; nothing was written)."""
    try:
        return work(), None
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None, 2
    except KeyboardInterrupt:
        interrupts.ignore_further()
        print(f"\ninterrupted ({interrupts.name()}): nothing was written", file=sys.stderr)
        return None, interrupts.exit_code()


@contextlib.contextmanager
def _progress():
    progress = _Progress()
    try:
        yield progress
    finally:
        progress.close()


def _run_assembly(args, cfg) -> int:
    """An assembly preset: its parts, the station's CalculiX map, the assembled Monte Carlo."""
    from .assembly import run_assembly
    if args.mode or args.reference or args.scheduler:
        print("error: --mode, --reference and --scheduler are a part's settings: give them in its [[parts]] table "
              "(an assembly measures every part as assembled)", file=sys.stderr)
        return 2
    def work():
        config = cfg.with_overrides(samples=args.samples, variants=args.variants, seed=args.seed)
        check_output(args.out, args.overwrite, inputs=(args.preset, *config.input_files()))
        print(f"PSE Variation: assembly '{config.name}' of {len(config.parts)} parts "
              f"({', '.join(p.name for p in config.parts)}), Q = {config.sampling.samples}, "
              f"K = {config.sampling.variants}")
        with _progress() as progress:
            result = run_assembly(config, progress=progress, allow_large=args.allow_large,
                                  failed=lambda: failure_folder(args.out))
        return result, result.save(args.out, overwrite=args.overwrite, inputs=(args.preset, *config.input_files()))

    done, code = _guarded(work)
    if done is None:
        return code
    result, folder = done
    s = result.summary()
    a = s["assembly"]
    for p in s["parts"]:
        r, y = p["radius_mm"], p["yield_assembled"]
        print(f"  {p['name']}: {p['vertices']} vertices, radii {r['min']:.3f} .. {r['max']:.3f} mm; "
              f"within its tolerance assembled {100 * y['value']:.2f}% (free {100 * p['yield_free']['value']:.2f}%)")
    y = a["yield"]
    c = a["counts"]
    print(f"assembly yield {100 * y['value']:.2f}% (95% CI {100 * y['ci95'][0]:.2f}-{100 * y['ci95'][1]:.2f}%); "
          f"{c['locators']} locators, {c['clamps']} clamps, {c['joints']} joints (largest snap {a['max_snap_mm']:.2f} mm); "
          f"CalculiX {a['calculix']['seconds']:.1f} s")
    for name, m in a["measures"].items():
        top = m["contributors"]["parts"][0]
        print(f"  {name}: mean {m['mean']:.3f} mm, std {m['std']:.3f} mm, Cpk {m['cpk']:.2f}; "
              f"driven by {top['part']} ({100 * top['share']:.0f} %)")
    for m in s["messages"]:
        print(f"note: {m}")
    print(f"wrote {folder}/study.npz, summary.json and parts/<name>/ in {s['timings_s']['total']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
