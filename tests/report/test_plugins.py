"""A layout and a claim of one's own plug into ``biris report`` from outside the package:
registered, looked up by the name a sweep gives, computed, rendered and judged."""

import dataclasses
import json
from dataclasses import dataclass

import pytest

import biris.report.claim as claim_registry
import biris.report.layout as layout_registry
from biris.experiments import Store, expand, run_sweep
from biris.report import build_report
from biris.report.claim import Claim, Verdict, register_claim
from biris.report.document import Para, Table
from biris.report.layout import Layout, SectionData, register_layout


@dataclass(frozen=True)
class JobCount(SectionData):
    """How many jobs a sweep has done.

    Attributes:
      done: the jobs done.
    """

    done: int = 0

    def summary(self):
        return {"done": self.done}


class JobCountLayout(Layout):
    name = "job-count"

    def compute(self, store, jobs, sweep):
        return JobCount(sweep, sum(j["status"] == "done" for j in jobs))

    def render(self, data, figs):
        return [Para(f"{data.done} jobs done."), Table([{"done": data.done}])]


def all_done(data, sections):
    total = data.sweep.counts.get("done", 0)
    verdict = "reproduced" if data.done == total else "not reproduced"
    return Verdict(verdict, f"{data.done}/{total} jobs", f"sweep {data.sweep.name}", (total,))


@pytest.fixture
def registries(monkeypatch):
    """Registrations made by a test go when it ends (the built-in ones made before)."""
    import biris.report.build  # noqa: F401

    monkeypatch.setattr(layout_registry, "_LAYOUTS", dict(layout_registry._LAYOUTS))
    monkeypatch.setattr(claim_registry, "_CLAIMS", dict(claim_registry._CLAIMS))


def test_a_layout_and_a_claim_of_ones_own(tmp_path, registries):
    register_layout(JobCountLayout())
    register_claim(Claim("X1", "every job of a count sweep is done", JobCount, all_done))
    sweep = expand({"name": "mine", "kind": "synthetic", "seeds": 2})
    sweep = dataclasses.replace(sweep, layout="job-count")
    with Store(tmp_path / "r.db") as st:
        assert not run_sweep(sweep, st, workers=1, progress=False).failed
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert "## Sweep `mine` (job-count)" in md and "2 jobs done." in md
    counts = {"done": 2, "failed": 0, "pending": 0, "running": 0}
    assert summary["mine"] == {"layout": "job-count", "counts": counts, "done": 2}
    (x1,) = [r for r in summary["claims"] if r["claim"].startswith("X1")]
    assert x1["claim"] == "X1 every job of a count sweep is done"
    assert (x1["verdict"], x1["evidence"], x1["sweep"]) == ("reproduced", "2/2 jobs", "mine")
    # the paper's claims are listed too, not run
    assert {r["verdict"] for r in summary["claims"] if r["claim"].startswith("C7")} == {
        "not testable: not run"
    }


def test_a_layout_nobody_registered_is_laid_out_plain(tmp_path, registries):
    sweep = expand({"name": "mine", "kind": "synthetic", "seeds": 2})
    sweep = dataclasses.replace(sweep, layout="nobody-registered")
    with Store(tmp_path / "r.db") as st:
        assert not run_sweep(sweep, st, workers=1, progress=False).failed
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Sweep `mine` (nobody-registered)" in md and "| job | variant | metric |" in md
    assert "claims" not in json.loads((tmp_path / "rep" / "summary.json").read_text())


def test_registering_refuses_what_is_no_layout_or_claim(registries):
    from biris.errors import InputError

    with pytest.raises(InputError, match="layout must be a Layout with a name"):
        register_layout(Layout())
    with pytest.raises(InputError, match="claim must be a Claim with a one-word id"):
        register_claim(Claim("X 1", "two words", JobCount, all_done))
