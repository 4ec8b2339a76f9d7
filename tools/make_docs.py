"""Regenerate the pictures of the documentation from the real demo, so that they cannot drift:
``docs/images/*.png`` (a turntable frame, the contact sheet, the envelope views, the risk map) from
``cli.py run presets/hinge_plate_six_sigma.toml`` on the built-in 26,352-vertex hinge plate, the
README's alt texts of those pictures from the same run, and ``docs/sidebar.md`` from the panels
drawn on the same part (``tools/sidebar_outline.py``), and ``docs/cli.md`` from every subcommand's
``--help`` (the command line's own words, so that no flag goes undocumented).

    .venv/bin/python tools/make_docs.py          (make docs)
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"
PRESET = ROOT / "presets" / "hinge_plate_six_sigma.toml"
#: The turntable frame shown at the top of the README (frame f shows variant f).
HERO_FRAME = 10


def run_demo(folder: Path) -> Path:
    """The demo study, as ``make demo`` runs it, into ``folder``."""
    out = folder / "demo"
    subprocess.run([sys.executable, str(ROOT / "pse_addon" / "cli.py"), "run", str(PRESET), "--out", str(out)],
                   check=True)
    return out


def alt_texts(study: Path) -> dict:
    """The README's alt text of each picture, from what the study holds."""
    summary = json.loads((study / "summary.json").read_text())
    arrays = np.load(study / "study.npz")
    rho = arrays["rho"][: len(arrays["displacements"])]
    worst = int(np.argmax(rho)) + 1
    factor = summary["display"]["exaggeration"]
    part = summary["part"]
    counts = " x ".join(str(c) for c in summary["envelope"]["counts"])
    return {
        "turntable.png": f"A turntable frame of the built-in hinge plate ({part['vertices']} vertices): variant "
                         f"{HERO_FRAME} (rho {rho[HERO_FRAME - 1]:.2f}, deformation x {factor:g}), coloured by its "
                         "deviation from nominal, with the legend Blender draws into every render",
        "contact_sheet.png": f"Contact sheet of the demo: the first {min(12, len(rho))} kept variants, each with "
                             f"its rho (largest {rho[:12].max():.2f})",
        "envelope.png": f"The hinge plate in its {counts} control net, spheres sized and coloured by influence "
                        "radius",
        "envelope_variant.png": f"Variant {worst}'s control net (the kept variant with the largest rho, "
                                f"{rho[worst - 1]:.2f}) displaced x {factor:g} beside the nominal net",
        "risk_map.png": "The demo part coloured by std / limit of its deviation over the study's samples"
                        if summary.get("yield", {}).get("value", 1) >= 1 else
                        "The demo part coloured by the probability of leaving the tolerance",
    }


def copy_images(study: Path) -> list:
    IMAGES.mkdir(parents=True, exist_ok=True)
    pairs = [(study / "turntable" / f"frame_{HERO_FRAME:04d}.png", "turntable.png")]
    pairs += [(study / name, name) for name in ("contact_sheet.png", "envelope.png", "envelope_variant.png",
                                               "risk_map.png")]
    for source, name in pairs:
        shutil.copyfile(source, IMAGES / name)
    return [name for _, name in pairs]


def rewrite_alt_texts(readme: Path, texts: dict) -> int:
    """Replace the alt text of every ``![...](docs/images/NAME)`` in the README; returns how many."""
    text = readme.read_text(encoding="utf-8")
    count = 0

    def alt(match):
        nonlocal count
        name = match.group(2)
        if name not in texts:
            return match.group(0)
        count += 1
        return f"![{texts[name]}](docs/images/{name})"
    text = re.sub(r"!\[([^\]]*)\]\(docs/images/([A-Za-z_]+\.png)\)", alt, text)
    readme.write_text(text, encoding="utf-8")
    return count


SUBCOMMANDS = ("run", "fit", "operations", "learn", "export", "sweep")


def write_cli_reference(target: Path) -> None:
    """``docs/cli.md``: the ``--help`` of every subcommand and of ``python -m core run``."""
    out = ["# The command line, as it describes itself", "",
           "Written by `make docs` from each subcommand's `--help` (`tools/make_docs.py`): the flags, their",
           "defaults and their help, exactly as `pse_addon/cli.py` prints them. What the command line",
           "promises (your files, exit codes, size limits) is in [reference.md](reference.md#the-command-line).", ""]
    for sub in SUBCOMMANDS:
        text = subprocess.run([sys.executable, str(ROOT / "pse_addon" / "cli.py"), sub, "--help"], check=True,
                              capture_output=True, text=True).stdout
        out += [f"## `{sub}`", "", "```", text.rstrip(), "```", ""]
    text = subprocess.run([sys.executable, "-m", "core", "run", "--help"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    out += ["## `python -m core run` (the engine alone, no Blender)", "", "```", text.rstrip(), "```", ""]
    target.write_text("\n".join(out), encoding="utf-8")


def main() -> int:
    write_cli_reference(ROOT / "docs" / "cli.md")
    with tempfile.TemporaryDirectory(prefix="pse_docs_") as tmp:
        study = run_demo(Path(tmp))
        names = copy_images(study)
        changed = rewrite_alt_texts(ROOT / "README.md", alt_texts(study))
    subprocess.run([sys.executable, str(ROOT / "tools" / "sidebar_outline.py")], check=True)
    print(f"wrote docs/images/: {', '.join(names)}; {changed} alt texts in README.md; docs/sidebar.md, docs/cli.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
