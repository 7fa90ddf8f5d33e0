"""A deployment's files laid out for a test or a first try: ``deploy/zenoh/*.json5`` with the folder they
name (``/etc/teleview``) and the ground station's address (``ground.example``) replaced by the test's own.

The files in ``deploy/`` are what a user installs; the two-host tests run exactly those, with only those
two strings replaced (:func:`install_zenoh_files`)."""

from __future__ import annotations

from pathlib import Path

#: The repository's ``deploy/`` folder.
DEPLOY = Path(__file__).resolve().parents[4] / "deploy"
#: What the deployment files name as the configuration folder and as the ground station's address.
ETC = "/etc/teleview"
GROUND_HOST = "ground.example"


def substitute(text: str, *, etc: Path, ground: str) -> str:
    return text.replace(ETC, str(etc)).replace(GROUND_HOST, ground)


def install_zenoh_files(etc: Path, ground: str) -> dict[str, Path]:
    """Each ``deploy/zenoh/NAME.json5`` written to ``etc/zenoh/`` with ``etc`` and ``ground`` put in;
    the paths by NAME."""
    out = etc / "zenoh"
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for source in sorted((DEPLOY / "zenoh").glob("*.json5")):
        target = out / source.name
        target.write_text(substitute(source.read_text(), etc=etc, ground=ground))
        written[source.stem] = target
    return written
