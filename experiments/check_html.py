"""Check a flip-book page (`flipbook.py`) in headless Chromium: it must be self-contained and
pass its own self-test.

The file may not reference anything outside itself (a `src`, `href` or CSS `url()` that is
not a `data:` URI or a fragment). Chromium then opens `page.html#selftest`, where the page
flips, toggles modes, changes the exposure, zooms and pans through synthetic events and
writes its verdict into `<pre id="selftest">`; the DOM is dumped after the scripts ran
(`--virtual-time-budget`). Exit status 0 only if both checks pass. Needs a `chromium` binary
(Debian: `apt-get install chromium`); it is no Python dependency.

Usage: python experiments/check_html.py page.html [--screenshot page.png] [--chromium PATH]
"""

import argparse
import html
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from jaxmis import io

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
VIRTUAL_TIME_MS = 30_000  # page time for loading and the self-test (virtual: runs faster)
TIMEOUT_S = 120  # wall-clock limit per Chromium run
REFERENCE = re.compile(r"""(?<![\w.-])(?:src|href)\s*=\s*(?:"([^"]*)"|'([^']*)'|([^\s>]+))"""
                       r"""|url\(\s*["']?([^"')]*)""", re.IGNORECASE)
VERDICT = re.compile(r'<pre id="selftest">(.*?)</pre>', re.DOTALL)


def find_chromium(path: str | None = None) -> str | None:
    """`path`, or the first of `BROWSERS` on the PATH; None if there is none."""
    if path:
        return shutil.which(path)
    return next(filter(None, map(shutil.which, BROWSERS)), None)


def external_references(text: str) -> list[str]:
    """Every `src` and `href` attribute and CSS `url()` in `text` that is not a `data:` URI
    or a fragment (`element.src = ...` in scripts is not an attribute)."""
    targets = ("".join(groups).strip() for groups in REFERENCE.findall(text))
    return [t for t in targets if not t.startswith(("data:", "#"))]


def _chromium(chromium: str, *arguments: str) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:  # a fresh profile: runs can overlap
        return subprocess.run(
            [chromium, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run",
             f"--user-data-dir={profile}", f"--virtual-time-budget={VIRTUAL_TIME_MS}",
             "--window-size=1400,1100", *arguments],
            capture_output=True, text=True, timeout=TIMEOUT_S)


def self_test(page: Path, chromium: str) -> tuple[bool, str]:
    """Run the page's self-test; returns (passed, the verdict or why there is none)."""
    try:
        run = _chromium(chromium, "--dump-dom", page.resolve().as_uri() + "#selftest")
    except subprocess.TimeoutExpired:
        return False, f"chromium did not finish within {TIMEOUT_S} s"
    verdict = VERDICT.search(run.stdout)
    if verdict is None:
        return False, (f"no <pre id=\"selftest\"> in the DOM (chromium exit {run.returncode}); "
                       f"chromium's stderr ends:\n{run.stderr[-2000:]}")
    text = html.unescape(verdict.group(1))
    return text.startswith("ok "), text


def screenshot(page: Path, chromium: str, path: Path) -> None:
    """A PNG of the page as it opens, written atomically."""
    with io.atomic_path(path) as tmp:
        run = _chromium(chromium, f"--screenshot={tmp}", page.resolve().as_uri())
        if run.returncode or not tmp.stat().st_size:
            raise RuntimeError(f"chromium wrote no screenshot:\n{run.stderr[-2000:]}")


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("page", type=Path)
    parser.add_argument("--screenshot", type=Path, help="also write a PNG of the page here")
    parser.add_argument("--chromium", help="the browser binary (default: the first of "
                        f"{', '.join(BROWSERS)} on the PATH)")
    args = parser.parse_args()
    chromium = find_chromium(args.chromium)
    if chromium is None:
        sys.exit("check_html: no chromium binary found (Debian: apt-get install chromium; "
                 "or pass --chromium PATH)")
    external = external_references(args.page.read_text(encoding="utf-8"))
    passed, verdict = self_test(args.page, chromium)
    version = subprocess.run([chromium, "--version"], capture_output=True, text=True).stdout
    print(f"{args.page}: self-test in {version.strip()}:\n{verdict}")
    if external:
        print("FAIL external references: " + ", ".join(external))
    if args.screenshot:
        screenshot(args.page, chromium, args.screenshot)
        print(f"screenshot: {args.screenshot}")
    sys.exit(0 if passed and not external else 1)


if __name__ == "__main__":
    main()
