"""index.html in headless Chromium at 1280 px: nothing wider than the page, every image loads."""

import shutil

import pytest

from recepfl import report
from recepfl.report.browser import CHROMIUM, check_layout

import contract_fixtures as cf

pytestmark = pytest.mark.skipif(shutil.which(CHROMIUM) is None,
                                reason="chromium is not installed here (.ci/run installs it: apt-get install -y chromium)")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory, rig, exact_modal):
    study = tmp_path_factory.mktemp("study")
    cf.write_study(study, rig, exact_modal)
    out = tmp_path_factory.mktemp("report") / "r"
    report.write_report(study, out)
    return out / "index.html"


@pytest.mark.slow
def test_report_fits_1280_px_and_every_image_loads(rendered):
    found = check_layout(rendered, width=1280)
    assert found["viewport"] == 1280
    assert found["images"] == len(list(rendered.parent.glob("*.png"))) >= 15
    assert found["broken"] == [], found["broken"]
    assert found["wide"] == [] and found["page"] <= 1280, found


@pytest.mark.slow
def test_the_check_sees_an_overflow_and_a_missing_image(tmp_path):
    # the probe itself can fail: a 3000 px table and an image that is not there
    page = tmp_path / "index.html"
    page.write_text("<!DOCTYPE html><html><body><table style='width:3000px'><tr><td>x</td></tr></table>"
                    "<img src='missing.png'></body></html>")
    found = check_layout(page, width=1280)
    assert found["broken"] == ["missing.png"]
    assert any(w.startswith("table") for w in found["wide"]) and found["page"] > 1280
