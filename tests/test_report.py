"""bench.report: headline card first, section order, side by side, self-contained; headless Chromium."""
import re

import pytest

from bench import browser, report
from bench.cli import main
from tests.runfolders import write_diagnostics, write_run

SECTIONS = ["Trajectory", "Error over time", "Renders vs ground truth", "Uncertainty", "Memory", "Loop events",
            "Latency", "All metrics, by kind"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from bench.eval.evaluate import evaluate_run

    root = tmp_path_factory.mktemp("report")
    a, b = write_run(root, "a"), write_run(root, "b", drift=0.004, loop=False, psnr_bias=10)
    return a, b, evaluate_run(a), evaluate_run(b)


@pytest.fixture(scope="module")
def page_a(runs):
    return report.build_report(runs[0])


def test_headline_card_first_then_sections_in_order(runs, page_a):
    ev = runs[2]
    page = page_a
    body = page[page.index("<body>"):]
    assert body.index('id=headline') < body.index("<h2>")  # the card comes before any section
    pos = [body.index(f"<h2>{s}</h2>") for s in SECTIONS]
    assert pos == sorted(pos)
    for alt in ("trajectory", "error over time", "renders every5/est", "uncertainty images", "uncertainty", "memory"):
        assert f'alt="{alt}"' in body, alt
    card = body[body.index("id=headline"):body.index("</table>")]
    for label in ("Depth L1 [cm]", "PSNR [dB]", "SSIM", "ATE RMSE [cm]", "Map [MB]", "tracking p50 / p95 [ms]",
                  "frames", "failures", "method and config"):
        assert label in card, label
    assert f"{ev['ate_rmse_cm']:.2f}" in card and f"{ev['psnr']:.2f}" in card  # the evaluator's numbers
    assert "20 / 20 processed, 0 dropped, 0 lost, 3 KF" in card
    assert "tracker <b>drift</b>" in card and "mapper <b>ngel</b>" in card
    grouped = body[body.index("<h2>All metrics, by kind</h2>"):]
    assert grouped.index("<h3>rendering</h3>") < grouped.index("<h3>trajectory</h3>")
    assert "render.every5.est.psnr" in grouped


def test_side_by_side(runs, tmp_path):
    a, b, ev_a, ev_b = runs
    assert main(["report", str(a), str(b), "--out", str(tmp_path / "c.html")]) == 0
    page = (tmp_path / "c.html").read_text()
    card = page[page.index("id=headline"):page.index("</table>")]
    assert card.count("<th>a<br>") == 1 and card.count("<th>b<br>") == 1
    row = re.search(r"<tr><td>ATE RMSE \[cm\]</td>(.*?)</tr>", card).group(1)
    assert re.findall(r">([\d.]+)<", row) == [f"{ev_a['ate_rmse_cm']:.2f}", f"{ev_b['ate_rmse_cm']:.2f}"]
    assert ev_b["ate_rmse_cm"] > ev_a["ate_rmse_cm"]
    assert page.count("<div class=cols>") >= 5


def test_self_contained(page_a):
    page = page_a
    refs = re.findall(r"""(?:src|href)\s*=\s*["']?([^"' >]+)""", page)
    assert refs and all(r.startswith("data:image/png;base64,") for r in refs)
    assert "http://" not in page and "https://" not in page and "<script" not in page


def test_missing_run_is_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "nope: not a folder" in capsys.readouterr().err  # bench.runfolder.require_finished


def _need_chromium():
    if browser.find_chromium() is None:
        pytest.skip("chromium not installed (apt-get install -y chromium; make test installs it)")


def test_chromium_loads_report_without_console_messages(runs, tmp_path):
    _need_chromium()
    a, b, _, _ = runs
    html = report.write_report([a, b], tmp_path / "c.html")
    res = browser.check_page(html, tmp_path / "shot.png")
    assert res.console == ()
    data = res.screenshot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_chromium_check_sees_console_errors(tmp_path):
    _need_chromium()  # negative control: the check above can fail
    p = tmp_path / "bad.html"
    p.write_text("<html><body><script>undefined_function();</script></body></html>")
    res = browser.check_page(p, tmp_path / "bad.png", size=(200, 200))
    assert any("undefined_function" in ln for ln in res.console)
    with pytest.raises(FileNotFoundError):
        browser.check_page(tmp_path / "none.html", tmp_path / "x.png")


def test_per_frame_and_failures_drawn(tmp_path):
    run = write_run(tmp_path, loop=False)
    write_diagnostics(run)
    page = report.build_report(run)
    card = page[page.index("id=headline"):page.index("</table>")]
    assert "lost at frames 3-3: tracking lost" in card
    assert "from per_frame.csv" in page


def test_headline_says_when_views_were_seen_through_the_keyframes_exposure(runs, page_a):
    assert "keyframes' exposure" not in page_a
    assert "keyframes' exposure" in report._method({"eval": {"exposure": "keyframes"}}, {})
    assert "keyframes' exposure" not in report._method({"eval": {"exposure": "canonical"}}, {})
