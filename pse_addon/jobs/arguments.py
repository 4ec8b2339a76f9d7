"""The command line's arguments: one parser, a sub-parser per subcommand (``run``, ``fit``,
``operations``, ``learn``, ``export``, ``sweep``), each with ``--verbose`` / ``--quiet``. A usage
error is a :class:`UsageError` (exit 2 with the message, never argparse's own exit).
"""

from __future__ import annotations

import argparse

from ... import core
from . import importers


class UsageError(ValueError):
    """A command line the tool cannot run: the message says what to change."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` instead of exiting."""

    def error(self, message):
        raise UsageError(message)


def parser() -> argparse.ArgumentParser:
    """The whole command line."""
    p = _Parser(prog="pse_addon/cli.py", description="PSE Variation: variation simulation of compliant parts.")
    common = argparse.ArgumentParser(add_help=False)
    talk = common.add_mutually_exclusive_group()
    talk.add_argument("--verbose", action="store_true", help="also show Blender's own log (renders, saves, EGL)")
    talk.add_argument("--quiet", action="store_true", help="only warnings, errors and the result (for scripts)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    add = sub.add_parser

    def add_parser(name, **kw):
        return add(name, parents=[common], **kw)
    sub.add_parser = add_parser
    for subcommand in (_run, _fit, _operations, _learn, _export, _sweep):
        subcommand(sub)
    return p


def _run(sub) -> None:
    """``run PRESET``: a study on a part."""
    run = sub.add_parser("run", help="run a study preset on a part")
    run.add_argument("preset", help="study preset (TOML), e.g. presets/hinge_plate_six_sigma.toml")
    run.add_argument("--mesh", help="part: STL, OBJ, PLY, glTF file, a CAE shell deck (.inp, .bdf, .nas), or "
                                    "file.blend:ObjectName (default: the built-in hinge plate)")
    run.add_argument("--unit", choices=sorted(importers.UNITS_MM),
                     help="unit of the mesh file (default mm; glTF: m, as its specification says)")
    run.add_argument("--out", default="out/study", help="output folder (default out/study)")
    run.add_argument("--overwrite", action="store_true", help="replace an earlier study in --out")
    run.add_argument("--threads", type=int, default=0,
                     help="threads of the engine's linear algebra and of CalculiX (default 0: all cores)")
    run.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                     help="run the Monte Carlo's tiles on this Dask distributed scheduler's workers (needs "
                          "'pip install distributed'; default: the preset's [compute] scheduler, else this machine)")
    run.add_argument("--allow-large", action="store_true",
                     help="run a study above the size limits (its time and memory estimate)")
    run.add_argument("--samples", type=int, help="Q, variants analysed (default: the preset's [sampling] samples, "
                                                 "else 10000)")
    run.add_argument("--variants", type=int, help="K, variants kept on the timeline (default: the preset's, else 50)")
    run.add_argument("--seed", type=int, help="random seed (default: the preset's, else 0)")
    run.add_argument("--mode", choices=["worst_case", "statistical"], help="zone mode (default: the preset's)")
    run.add_argument("--reference", choices=list(core.reference.datums.MODES),
                     help="how deviations are measured (default: the preset's [reference], else nominal)")
    run.add_argument("--ccx", help="CalculiX executable for the restrained analysis (default: PSE_CCX, then ccx on "
                                   "the PATH)")
    run.add_argument("--keep-failed", metavar="DIR",
                     help="where a failed CalculiX run's decks and messages are kept (default: beside --out, as "
                          "OUT.ccx-failed-N; --out itself stays as it was)")
    run.add_argument("--exaggerate", default="auto",
                     help="display scale F of the variation in the viewport, renders and study.blend: a number, or "
                          "'auto' (default: the largest deviation shows as about 2%% of the part's size)")
    run.add_argument("--no-render", action="store_true", help="skip the turntable and images")
    run.add_argument("--engine", choices=["workbench", "cycles"], default="workbench",
                     help="render engine (default workbench; cycles renders on the CPU, slower)")
    run.add_argument("--frames", type=int, default=36, help="turntable frames (default 36)")
    run.add_argument("--show-envelope", action="store_true",
                     help="the control nets and the zone spheres also in the turntable (always in envelope.png)")
    run.add_argument("--resolution", default="640x480", help="image size WIDTHxHEIGHT (default 640x480)")
    run.add_argument("--sweep", action="store_true", help="add the resolution sweep to the report")


def _fit(sub) -> None:
    """``fit STUDY --measured FILE``."""
    fit = sub.add_parser("fit", help="fit a measured part (mesh or scan) to a study's zones")
    fit.add_argument("study", help="study folder (written by run)")
    fit.add_argument("--measured", required=True,
                     help="measured part: mesh file, file.blend:Object, or a point cloud (.xyz, .csv, .txt, .npy)")
    fit.add_argument("--unit", choices=sorted(importers.UNITS_MM),
                     help="unit of the measured file (default mm; glTF: m)")
    fit.add_argument("--out", help="output folder (default STUDY/fit)")
    fit.add_argument("--overwrite", action="store_true", help="replace an earlier fit in --out")
    fit.add_argument("--noise", type=float, default=0.01, help="measurement noise, mm (capture threshold; default 0.01)")
    fit.add_argument("--register", action="store_true",
                     help="also find the scan's rigid placement (best fit first, then with the control moves)")
    fit.add_argument("--correspondence", choices=["auto", "vertices", "scan"], default="auto",
                     help="vertices: the measured mesh has the part's vertices in order; scan: point to surface; "
                          "auto (default): vertices only for the part's own mesh (the same faces)")


def _operations(sub) -> None:
    """``operations STUDY --pattern P``."""
    ops = sub.add_parser("operations", help="variants of a manufacturing operation, inside a study's zones")
    ops.add_argument("study", help="study folder (written by run)")
    ops.add_argument("--pattern", required=True, choices=list(core.sampling.operations.PATTERNS))
    ops.add_argument("--count", type=int, default=9, help="variants, amplitudes from -max to +max (default 9)")
    ops.add_argument("--to-limit", action="store_true",
                     help="scale to the amplitude where the part reaches its tolerance (rho = 1), not to the zones")
    ops.add_argument("--axis", choices=["u", "v", "w"], help="pattern axis (default: the longest)")
    ops.add_argument("--direction", choices=["u", "v", "w"], help="move direction (default: the shortest axis)")
    ops.add_argument("--out", help="output folder (default STUDY/operations_PATTERN)")
    ops.add_argument("--overwrite", action="store_true", help="replace earlier operation variants in --out")
    ops.add_argument("--allow-large", action="store_true", help="run above the memory limit (its estimate)")


def _learn(sub) -> None:
    """``learn STUDY --measured FOLDER``."""
    ln = sub.add_parser("learn", help="learn the variation of a batch of measured parts: mean, covariance, modes")
    ln.add_argument("study", help="study folder (written by run)")
    ln.add_argument("--measured", required=True, help="folder of measured parts (meshes or point clouds)")
    ln.add_argument("--unit", choices=sorted(importers.UNITS_MM),
                    help="unit of the measured files (default mm; glTF: m)")
    ln.add_argument("--register", action="store_true", help="register each scan (rigid placement) while fitting")
    ln.add_argument("--noise", type=float, default=0.01, help="measurement noise, mm (default 0.01)")
    ln.add_argument("--out", help="output folder (default STUDY/learn)")
    ln.add_argument("--overwrite", action="store_true", help="replace an earlier learning in --out")


def _export(sub) -> None:
    """``export STUDY --format F``."""
    ex = sub.add_parser("export", help="write a study's variants for CAE or CAD (one file per variant + the nominal)")
    ex.add_argument("study", help="study folder (written by run)")
    ex.add_argument("--format", required=True, choices=list(core.study.export.FORMATS),
                    help="inp / bdf: the study's own deck with new node coordinates; stl, ply, obj; csv")
    ex.add_argument("--variants", help="which variants, e.g. 1-10,25 (default: all)")
    ex.add_argument("--out", help="output folder (default STUDY_FORMAT beside the study)")
    ex.add_argument("--overwrite", action="store_true", help="replace an earlier export in --out")
    ex.add_argument("--deck", help="the study's deck, where it is not in the study folder")


def _sweep(sub) -> None:
    """``sweep PRESET``."""
    sw = sub.add_parser("sweep", help="resolution sweep: counts 2..6, Bezier and B-spline envelopes")
    sw.add_argument("preset", help="study preset (TOML): tolerance and zone settings")
    sw.add_argument("--mesh", help="part (default: the built-in hinge plate)")
    sw.add_argument("--unit", choices=sorted(importers.UNITS_MM),
                    help="unit of the mesh file (default mm; glTF: m)")
    sw.add_argument("--max-count", type=int, default=6, help="largest control-point count per axis (default 6)")
    sw.add_argument("--samples", type=int, default=300, help="variants sampled per envelope (default 300)")
    sw.add_argument("--out", default="out/sweep", help="output folder (default out/sweep)")
    sw.add_argument("--overwrite", action="store_true", help="replace an earlier sweep in --out")
    sw.add_argument("--allow-large", action="store_true",
                    help="run a sweep above the size limits (the estimate of its largest envelope)")
    sw.add_argument("--ccx", help="CalculiX executable for a restrained preset (default: PSE_CCX, then ccx on the "
                                  "PATH)")
