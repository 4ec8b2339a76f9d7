"""The main job behind the command line: import the part, run the study it
parsed through the same step functions as the panel's operators, write the
bundle, study.blend, renders and the report into a staging folder that
becomes ``--out`` only when complete (see :mod:`core.study.folders`).

Interrupts (KeyboardInterrupt, which ``cli.py`` raises for SIGINT and
SIGTERM too) pass through to the launcher, which gives exit code 130 / 143
once every staging and temporary folder is gone."""

from __future__ import annotations

import argparse
import contextlib
import errno
import io
import json
import shutil
import sys
import time
import traceback
from pathlib import Path

import bpy

from ... import core
from .. import names, runner, units
from ..progress import Progress
from ..scene import mesh as bridge_mesh
from ..scene import saving
from . import cae, importers, render, report, tools
from .arguments import UsageError, parser
from .output import EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, OUTPUT, Bar, keep_blender_log, say, shown


def main(argv) -> int:
    t0 = time.perf_counter()
    try:
        args = parser().parse_args(argv)
        OUTPUT["quiet"] = bool(getattr(args, "quiet", False))
        if args.command == "run":
            if args.frames < 1:
                raise UsageError("--frames must be >= 1")
            if args.threads < 0:
                raise UsageError("--threads must be >= 0 (0: all cores)")
            args.resolution = _resolution_arg(args.resolution)
            return _run(args, t0)
        if args.command == "fit":
            return tools.fit(args, t0)
        if args.command == "operations":
            if args.count < 1:
                raise UsageError("--count must be >= 1")
            return tools.operations(args, t0)
        if args.command == "export":
            return tools.export(args, t0)
        if args.command == "learn":
            return tools.learn(args, t0)
        if args.max_count < 2 or args.samples < 1:
            raise UsageError("--max-count must be >= 2 and --samples >= 1")
        return _sweep(args, t0)
    except UsageError as exc:
        print(f"error: {exc}\n(see: pse_addon/cli.py run --help)", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as exc:            # --help
        return EXIT_OK if not exc.code else EXIT_USAGE
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (PermissionError, IsADirectoryError, NotADirectoryError, FileNotFoundError) as exc:
        print(f"error: {exc.strerror or exc}: {exc.filename or ''}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            print(_DISK_FULL.format(where=f" writing {exc.filename}" if exc.filename else ""), file=sys.stderr)
            return EXIT_INTERNAL
        print(f"error: {exc.strerror or exc}{': ' + str(exc.filename) if exc.filename else ''}", file=sys.stderr)
        return EXIT_INTERNAL
    except RuntimeError as exc:
        if "No space left on device" not in str(exc):   # Blender's operators report a full disk so
            traceback.print_exc()
            print("internal error: please report it with the traceback above", file=sys.stderr)
            return EXIT_INTERNAL
        print(_DISK_FULL.format(where=" (Blender: " + str(exc).strip() + ")"), file=sys.stderr)
        return EXIT_INTERNAL
    except Exception:
        traceback.print_exc()
        print("internal error: please report it with the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


_DISK_FULL = ("error: the disk is full{where}; nothing was written, and --out is as it was: free some space "
              "and run again")


def _run(args, t0) -> int:
    preset = core.assembly.load_preset(args.preset)
    if isinstance(preset, core.assembly.AssemblyConfig):
        from .assembly_run import run_assembly_job
        return run_assembly_job(args, preset, t0, _save_blend,
                                lambda progress, t0: say(f"  time: {progress.timeline(since=t0)}"), failed_runs)
    cfg = core.StudyConfig.from_toml(args.preset, samples=args.samples, variants=args.variants,
                                     seed=args.seed, mode=args.mode, **{"reference.mode": args.reference,
                                                                        "compute.scheduler": args.scheduler})
    exaggerate = _exaggeration_arg(args.exaggerate)
    inputs = (args.preset, args.mesh, *cfg.input_files())      # the preset, the part, its mating surfaces
    out = core.study.folders.check_output(args.out, args.overwrite, inputs=inputs)   # refuse before any work
    if cfg.compute.scheduler:
        client = core.analysis.cluster.client_for(cfg.compute.scheduler)       # unreachable: exit 2 before any work
        say(f"  Monte Carlo on the Dask cluster at {cfg.compute.scheduler} "
            f"({len(client.scheduler_info()['workers'])} workers)")
    with core.runtime.interrupts.deferred():     # Blender's own handlers run while it reads its home file
        bpy.ops.wm.read_homefile(use_empty=True)
    say(f"PSE Variation: preset '{cfg.name}'")
    progress = Progress(None, echo=not OUTPUT["quiet"], say=say)
    scene, part = _open_part(args, progress)
    with core.study.folders.staging_folder(out, kind="study", overwrite=args.overwrite, inputs=inputs) as tmp:
        say(f"  study: Q = {cfg.sampling.samples}, K = {cfg.sampling.variants}, {cfg.zones.mode}")
        mates = _load_mates(cfg, args, scene)
        compliant = {"ccx": args.ccx, "keep": tmp / "ccx", "failed": failed_runs(args, out),
                     "node_ids": importers.deck_node_ids(part), "element_ids": importers.deck_element_ids(part),
                     "deck_material": cae.deck_material(args.mesh) if args.mesh else None}
        inputs = runner.study_inputs(bpy.context, part, cfg, allow_large=args.allow_large, mates=mates,
                                     compliant=compliant, threads=args.threads)
        for note in inputs.geo.notes:
            progress.note(note)
        result = runner.compute_study(inputs, progress)
        labels = _pattern_labels(result)         # the last use of the weights here: apply_study drops them
        progress("scene", 0.0)
        result, notes = runner.apply_study(bpy.context, part, inputs, result, exaggerate, release_weights=True)
        for note in notes:
            progress.note(note)
        say(f"  display: deformation x {result.display['exaggeration']:g}"
            f"{' (auto)' if exaggerate == 'auto' else ''}")
        bundle = result.bundle()
        _record_deck(args, part, scene, bundle, tmp)
        bundle.write_files(tmp)
        core.runtime.memory.release_free_memory()        # the bundle's buffers, before the report's plots
        images = {}
        if not args.no_render:
            progress("render", 0.0)
            images = _render(args, scene, part, result, tmp)
        extras = _report_extras(args, cfg, result, labels, tmp, progress)
        progress("report", 0.0)
        report.write_report(tmp / "report.html", bundle.summary, bundle, images, extras)
        # The study's arrays, all written by now, are dropped before Blender writes the file; the
        # save does not evaluate the scene, which would copy every shape key (see saving.py).
        s = bundle.summary
        del result, bundle, extras
        core.runtime.memory.release_free_memory()
        progress("saving", 0.0)
        _save_blend(args, scene, tmp / "study.blend")
        keep_blender_log(tmp)
    _say_result(out, s, progress, t0)
    return EXIT_OK


def _open_part(args, progress):
    """The part read into the (empty) scene, active and selected; what its import left out is noted.
    Returns (scene, part)."""
    scene = bpy.context.scene
    progress.begin("part", show=False)           # the next line says what it read
    part = _load_part(args, scene)
    say(f"  part '{part.name}': {len(part.data.vertices)} vertices "
        f"(1 unit = {units.mm_per_unit(scene):g} mm)")
    for note in part.get(names.IMPORT_NOTES, []):
        progress.note(str(note))
    bpy.context.view_layer.objects.active = part
    part.select_set(True)
    return scene, part


def _save_blend(args, scene, path: Path) -> None:
    """The study's .blend, opening on variant 1 (Blender's own save messages only with --verbose)."""
    scene.frame_current = 1
    with contextlib.redirect_stdout(io.StringIO()) if not args.verbose else contextlib.nullcontext():
        saving.save_copy_unevaluated(path)
    for leftover in path.parent.glob("*.blend1"):
        leftover.unlink()


def _report_extras(args, cfg, result, labels, tmp: Path, progress) -> dict:
    """What the report shows beside the study: the variants' operation labels and, with --sweep,
    the resolution sweep."""
    extras = {"labels": labels}
    if args.sweep:
        progress("resolution sweep", 0.0)
        extras["sweep"] = _sweep_rows(cfg, result.vertices, result.normals, result.limits, datum=result.reference)
        extras["sweep_plot"] = report.sweep_plot(extras["sweep"], tmp / "sweep.png")
    return extras


def _say_result(out: Path, s: dict, progress, t0: float) -> None:
    """The run's last lines: each phase's own time, the yield and radii, and what it wrote (the
    notes were printed as they arose)."""
    say(f"  time: {progress.timeline(since=t0)}")
    y, cal = s["yield"], s.get("calibration")
    radii = f"radii {s['zones']['radius_mm']['min']:.3f}-{s['zones']['radius_mm']['max']:.3f} mm"
    if cal and cal.get("check"):
        # The calibration set's yield is the target by construction: the fresh set's is the one that tells.
        c = cal["check"]
        say(f"part-level yield {100 * c['yield']:.2f}% (95% CI {100 * c['ci95'][0]:.2f}-{100 * c['ci95'][1]:.2f}%) "
            f"on a fresh sample set, calibrated to {cal['target_yield']:g}; {radii}", result=True)
    else:
        say(f"part-level yield {100 * y['value']:.2f}% (95% CI {100 * y['ci95'][0]:.2f}-{100 * y['ci95'][1]:.2f}%), "
            f"{radii}", result=True)
    files = [f"{p.name}{'/' if p.is_dir() else ''}" for p in sorted(out.iterdir()) if not p.name.startswith(".")]
    say(f"wrote {shown(out)}/ in {time.perf_counter() - t0:.1f} s: {', '.join(files)}", result=True)


def _record_deck(args, part, scene, bundle, tmp: Path) -> None:
    """A study made from a CAE deck keeps the deck (a copy, with its SHA-256) and its node IDs, so
    that ``export --format inp|bdf`` writes that deck with new coordinates."""
    if not args.mesh or Path(args.mesh).suffix.lower() not in cae.FORMATS:
        return
    ids = importers.deck_node_ids(part)
    if ids is None or len(ids) != len(bundle.vertices):
        return
    info = cae.source_info(args.mesh, units.mm_per_unit(scene))
    bundle.arrays["node_ids"] = ids
    bundle.summary["part"]["source"] = info
    # its includes inlined: the copy stands on its own
    (tmp / core.study.export.SOURCE_DECK.format(info["suffix"])).write_bytes(core.geometry.decks.deck_bytes(args.mesh))


def _resolution_arg(text):
    try:
        w, h = (int(x) for x in str(text).lower().split("x"))
    except ValueError:
        raise UsageError(f"--resolution must be WIDTHxHEIGHT, e.g. 1280x720; got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise UsageError(f"--resolution must lie between 16x16 and 8192x8192, got {text!r}")
    return w, h


def _exaggeration_arg(text):
    if text == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--exaggerate must be a number > 0 or 'auto', got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise UsageError(f"--exaggerate must be a number > 0 or 'auto', got {text!r}")
    return value


def failed_runs(args, out):
    """Where a failed CalculiX run's decks and messages go: a new folder beside ``out``
    (``<out>.ccx-failed-N``), or ``--keep-failed DIR``; made only when a run fails."""
    if getattr(args, "keep_failed", None):
        return lambda: core.reference.ccx_failures.failure_folder(Path(args.keep_failed) / "ccx-failed")
    return lambda: core.reference.ccx_failures.failure_folder(out)


def _load_mates(cfg, args, scene) -> dict:
    """Mating surfaces of the gap measures named by file (relative to the preset), as (vertices mm, faces)."""
    mates = {}
    for m in cfg.measures:
        name = m.get("mate")
        if not name or name in mates or name in core.geometry.parts.BUILTIN_MATES:
            continue
        base = Path(cfg.source).parent if cfg.source else Path.cwd()
        path = (base / name) if not Path(name).is_absolute() else Path(name)
        if not path.is_file():
            raise ValueError(f"measure '{m['name']}': mating surface not found: {path}")
        obj, file_mm = importers.import_part(str(path), scene)
        mm = importers.UNITS_MM[args.unit] if args.unit else (file_mm or 1.0)
        geo = bridge_mesh.read_mesh_arrays(obj, mm)
        bpy.data.objects.remove(obj)
        mates[name] = geo
    return mates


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
    render.setup_turntable(scene, part, frames=frames, engine=args.engine, resolution=args.resolution,
                           show_envelope=args.show_envelope)
    scene.frame_start, scene.frame_end = 1, max(frames, len(result.displacements))
    bar = Bar("turntable", frames)
    bar(0)                                      # the phase starts (a line, or the empty bar on a terminal)
    paths = render.render_frames(scene, tmp / "turntable", frames, progress=bar)
    say("    encoding turntable.mp4")
    render.encode_mp4(tmp / "turntable", frames, tmp / "turntable.mp4")
    say("    contact sheet and risk map")
    stills = render.render_contact_sheet(scene, part, tmp / "variants", result.mc.rho)
    sheet = report.contact_sheet(stills, result.mc.rho, tmp / "contact_sheet.png",
                                 exaggeration=result.display.get("exaggeration", 1.0))
    shutil.rmtree(tmp / "variants", ignore_errors=True)
    # Where no vertex ever left the tolerance, the spread (std / limit) shows where the risk would come from.
    which = "RISK" if result.mc.exceed_prob[result.limits.required].max() > 0 else "STD"
    risk = render.render_risk_map(scene, part, tmp / "risk_map.png", which)
    images = {"turntable": paths[0], "contact_sheet": sheet, "risk_map": risk, "risk_kind": which}
    say("    envelope views")
    K = len(result.displacements)
    images.update(render.render_envelope(scene, part, tmp, result.display.get("exaggeration", 1.0),
                                         result.mc.rho[:K]))
    if result.free_mc is not None:          # a restrained study: the free state's risk beside it
        images["risk_map_free"] = render.render_risk_map(scene, part, tmp / "risk_map_free.png", "RISK_FREE")
    render.setup_turntable_visibility(part, args.show_envelope)   # the saved file renders as the run did
    scene.frame_end = len(result.displacements)
    return images


def _pattern_labels(result, count=12):
    """Share of bend / twist / stretch / punch in the first kept variants' shapes."""
    ops = core.sampling.operations
    env = result.envelope
    pats = {}
    for k in ops.PATTERNS:
        try:
            pats[k] = ops.pattern(env, k, frozen=result.zones.frozen)
        except ValueError:       # every point the pattern would move is frozen
            continue
    D = result.displacements[:count]
    if not pats or not len(D):
        return None
    W = result.weights
    return ops.label_variants(W, result.normals, pats, D)


def _sweep_rows(cfg, vertices, normals, limits, max_count=6, samples=300, datum=None):
    """The study's own envelope and its six neighbours first, then the default sweep, each measured as
    the study measures (``datum``: its deviation reference)."""
    z = cfg.zones
    return core.validation.sweep.resolution_sweep(vertices, normals, limits,
                                       envelopes=core.validation.sweep.around_study(cfg.envelope, max_count),
                                       mode=z.mode, eta=z.eta, max_radius=z.max_radius or None,
                                       padding=cfg.envelope.padding, samples=samples, seed=cfg.sampling.seed,
                                       frame=cfg.envelope.frame, datum=datum)


def _sweep(args, t0) -> int:
    cfg = core.StudyConfig.from_toml(args.preset)
    inputs = (args.preset, args.mesh, *cfg.input_files())      # the preset, the part, its mating surfaces
    out = core.study.folders.check_output(args.out, args.overwrite, inputs=inputs)   # refuse before any work
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    part = _load_part(argparse.Namespace(mesh=args.mesh, unit=args.unit), scene)
    geo = bridge_mesh.read_part(part, bpy.context.evaluated_depsgraph_get(), scene)
    estimate = core.runtime.budget.estimate_envelopes(
        len(geo.vertices), core.validation.sweep.around_study(cfg.envelope, args.max_count), cfg.zones.mode)
    over = estimate.over_limit()
    if over and not args.allow_large:
        raise ValueError(f"this sweep is too large to run by default ({', '.join(over)}): {estimate.describe()} "
                         "for its largest envelope; give a smaller --max-count, or allow large jobs (--allow-large)")
    if cfg.reference.mode == "restrained":
        say("  fixture influence coefficients (CalculiX), once for every envelope")
    prep = core.study.preparation.prepare_study(cfg, geo.vertices, geo.faces, geo.groups,
                                                compliant={"ccx": args.ccx})
    say(f"PSE Variation: resolution sweep on '{part.name}' ({len(geo.vertices)} vertices), deviations "
        f"{prep.reference.describe()}")
    rows = _sweep_rows(cfg, prep.vertices, prep.normals_safe, prep.limits, args.max_count, args.samples,
                       datum=prep.reference)
    with core.study.folders.staging_folder(out, kind="sweep", overwrite=args.overwrite, inputs=inputs) as tmp:
        (tmp / "sweep.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
        plot = report.sweep_plot(rows, tmp / "sweep.png")
        report.write_sweep_report(tmp / "sweep.html", rows, plot)
        keep_blender_log(tmp)
    for r in rows:
        say(f"  {r['label']:<18} g={r['g']:<4} radius mean {r['radius_mean_mm']:.3f} mm, variation RMS "
            f"{r['rms_variation_mm']:.4f} mm, reference fit RMS {r['reference_fit_rms_mm']:.4f} mm")
    say(f"wrote {shown(out)}/sweep.json, sweep.png, sweep.html in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK
