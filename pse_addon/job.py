"""The main job behind the command line: import the part, run the study through
the same operators as the panel, write the bundle, study.blend, renders and
the report into a staging folder that replaces ``--out`` only when complete."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
import traceback
from pathlib import Path

import bpy

from .. import core
from . import bridge_mesh, importers, presets, render, report, runner, store

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE = 0, 1, 2


class UsageError(ValueError):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="pse_addon/cli.py", description="PSE Variation: variation simulation of compliant parts.")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a study preset on a part")
    run.add_argument("preset", help="study preset (TOML), e.g. presets/hinge_plate_six_sigma.toml")
    run.add_argument("--mesh", help="part: STL, OBJ, PLY, glTF file, or file.blend:ObjectName "
                                    "(default: the built-in hinge plate)")
    run.add_argument("--unit", choices=sorted(importers.UNITS_MM), help="unit of the mesh file (default mm)")
    run.add_argument("--out", default="out/study", help="output folder (default out/study)")
    run.add_argument("--samples", type=int, help="Q, variants analysed")
    run.add_argument("--variants", type=int, help="K, variants kept on the timeline")
    run.add_argument("--seed", type=int, help="random seed")
    run.add_argument("--mode", choices=["worst_case", "statistical"], help="zone mode")
    run.add_argument("--no-render", action="store_true", help="skip the turntable and images")
    run.add_argument("--engine", choices=["workbench", "cycles"], default="workbench", help="render engine")
    run.add_argument("--frames", type=int, default=36, help="turntable frames (default 36)")
    return p


def say(text: str) -> None:
    print(text, flush=True)


def main(argv) -> int:
    t0 = time.perf_counter()
    try:
        args = parser().parse_args(argv)
        if args.frames < 1:
            raise UsageError("--frames must be >= 1")
        return _run(args, t0)
    except UsageError as exc:
        print(f"error: {exc}\n(see: pse_addon/cli.py run --help)", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as exc:            # --help
        return EXIT_OK if not exc.code else EXIT_USAGE
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("\ninterrupted: the output folder was left as it was", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception:
        traceback.print_exc()
        print("internal error: please report it with the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


def _run(args, t0) -> int:
    cfg = core.StudyConfig.from_toml(args.preset, samples=args.samples, variants=args.variants,
                                     seed=args.seed, mode=args.mode)
    out = Path(args.out).resolve()     # Blender may resolve relative paths against other folders
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    say(f"PSE Variation: preset '{cfg.name}'")
    part = _load_part(args, scene)
    say(f"  part '{part.name}': {len(part.data.vertices)} vertices "
        f"(1 unit = {1000 * scene.unit_settings.scale_length:g} mm)")
    frozen = presets.apply_config(part.pse, cfg)
    counts = tuple(part.pse.counts)
    store.set_frozen(part, counts, core.resolve_frozen(
        [tuple(f) if isinstance(f, list) else f for f in frozen] or None, counts))
    bpy.context.view_layer.objects.active = part
    part.select_set(True)
    with core.study.staging_folder(out) as tmp:
        say(f"  study: Q = {cfg.sampling.samples}, K = {cfg.sampling.variants}, {cfg.zones.mode}")
        try:
            bpy.ops.pse.variants_generate()
        except RuntimeError as exc:
            msg = str(exc).strip().removeprefix("Error:").strip()
            if msg.startswith("internal error"):
                raise RuntimeError(msg) from None
            raise ValueError(msg) from None
        result = runner.LAST_RESULTS[part.name]
        bundle = result.bundle()
        bundle.write_files(tmp)
        images = {}
        if not args.no_render:
            images = _render(args, scene, part, result, tmp)
        say("  report")
        report.write_report(tmp / "report.html", bundle.summary, bundle, images)
        scene.frame_set(1)
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp / "study.blend"), copy=True, check_existing=False,
                                    compress=True)
        for leftover in tmp.glob("*.blend1"):
            leftover.unlink()
    s = bundle.summary
    y = s["yield"]
    say(f"part-level yield {100 * y['value']:.2f}% (95% CI {100 * y['ci95'][0]:.2f}-{100 * y['ci95'][1]:.2f}%), "
        f"radii {s['zones']['radius_mm']['min']:.3f}-{s['zones']['radius_mm']['max']:.3f} mm")
    for m in s["messages"]:
        say(f"note: {m}")
    say(f"wrote {args.out}/ in {time.perf_counter() - t0:.1f} s:")
    for p in sorted(out.iterdir()):
        say(f"  {p.name}{'/' if p.is_dir() else ''}")
    return EXIT_OK


def _load_part(args, scene):
    if args.mesh is None:
        if args.unit not in (None, "mm"):
            raise UsageError("--unit applies to --mesh files (the built-in part is in mm)")
        scene.unit_settings.scale_length = 0.001
        geo = core.hinge_plate()
        return bridge_mesh.create_part_object(geo.name, geo.vertices, geo.faces, scene, geo.groups)
    obj, file_mm = importers.import_part(args.mesh, scene)
    mm = importers.UNITS_MM[args.unit] if args.unit else (file_mm or 1.0)
    scene.unit_settings.scale_length = mm / 1000.0
    scene.unit_settings.system = "METRIC"
    return obj


def _render(args, scene, part, result, tmp: Path) -> dict:
    frames = args.frames
    render.setup_turntable(scene, part, frames=frames, engine=args.engine)
    scene.frame_start, scene.frame_end = 1, max(frames, len(result.displacements))
    t = time.perf_counter()
    paths = render.render_frames(scene, tmp / "turntable", frames,
                                 progress=lambda f, n: say(f"  turntable frame {f}/{n} "
                                                           f"({time.perf_counter() - t:.1f} s)")
                                 if f == 1 or f % 6 == 0 or f == n else None)
    say("  encoding turntable.mp4")
    render.encode_mp4(tmp / "turntable", frames, tmp / "turntable.mp4")
    say("  contact sheet and risk map")
    stills = render.render_contact_sheet(scene, part, tmp / "variants", result.mc.rho)
    sheet = report.contact_sheet(stills, result.mc.rho, tmp / "contact_sheet.png")
    shutil.rmtree(tmp / "variants", ignore_errors=True)
    # Where no vertex ever left the tolerance, the spread (std / limit) shows where the risk would come from.
    which = "RISK" if result.mc.exceed_prob[result.limits.required].max() > 0 else "STD"
    risk = render.render_risk_map(scene, part, tmp / "risk_map.png", which)
    scene.frame_end = len(result.displacements)
    return {"turntable": paths[0], "contact_sheet": sheet, "risk_map": risk, "risk_kind": which}
