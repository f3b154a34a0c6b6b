"""Screenshots of the pages for docs/img/ (and a look at them as a user
would): a real service on a temporary data dir, the case study planned,
the review page in Debian's chromium at a 768 px tablet and a 1280 px
desktop width.

    .venv/bin/python scripts/screenshots.py [OUT_DIR]   (default docs/img)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from playwright.sync_api import sync_playwright  # noqa: E402

from tests.live import Service  # noqa: E402

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-quic", "--no-first-run", "--disable-component-update", "--disable-sync"]


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "img"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(Path(tmp))
        svc.create_user("oto", "operator", "screenshots-pw")
        svc.start()
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
                for width, height in ((768, 1024), (1280, 900)):
                    page = browser.new_page(viewport={"width": width, "height": height})
                    page.goto(svc.url + "/login")
                    page.fill("#name", "oto")
                    page.fill("#password", "screenshots-pw")
                    page.click("button[type=submit].primary")
                    if width == 768:
                        page.goto(svc.url + "/sessions/new")
                        page.check("input[value=case-mixed]")
                        page.click("button.primary[value=create]")
                        page.wait_for_selector("[data-testid=floor-map]", timeout=60000)
                    else:
                        page.goto(svc.url + "/sessions/1")
                    time.sleep(0.3)
                    page.screenshot(path=str(out / f"review-{width}.png"), full_page=True)
                    page.goto(svc.url + "/")
                    page.screenshot(path=str(out / f"sessions-{width}.png"))
                    page.close()
                browser.close()
        finally:
            svc.close()
    print(f"screenshots in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
