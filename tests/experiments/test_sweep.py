"""Sweep files: expansion into jobs, stable job ids, overrides and bad input."""

import re
from pathlib import Path

import pytest

from biris.experiments import apply_overrides, expand, load_sweep
from biris.experiments.sweep import load_spec

ROOT = Path(__file__).resolve().parents[2]


def spec(**kw):
    base = {
        "name": "s",
        "kind": "synthetic",
        "seeds": 4,
        "seed_group": 2,
        "grid": {"mean": [0.0, 1.0, 2.0]},
    }
    base.update(kw)
    return base


def test_expansion_is_grid_times_variants_times_seed_groups():
    sw = expand(spec(variant=[{"label": "a"}, {"label": "b", "n_metrics": 1}]))
    assert len(sw.jobs) == 3 * 2 * 2
    assert {j.seeds for j in sw.jobs} == {(0, 1), (2, 3)}
    assert len({j.job_id for j in sw.jobs}) == len(sw.jobs)
    assert {j.label for j in sw.jobs} == {"a", "b"}
    # defaults are filled in, so the id does not depend on how a value was written
    full = expand(spec(fixed={"n_metrics": 3, "sleep_s": 0.0}))
    assert [j.job_id for j in full.jobs] == [j.job_id for j in expand(spec()).jobs]
    assert full.jobs[0].params == {
        "mean": 0.0,
        "n_metrics": 3,
        "curve_points": 20,
        "sleep_s": 0.0,
        "fail": False,
    }


def test_job_id_changes_with_params_seeds_and_version():
    a = expand(spec()).jobs[0]
    assert expand(spec(fixed={"n_metrics": 4})).jobs[0].job_id != a.job_id
    assert expand(spec(seeds=[5, 6])).jobs[0].job_id != a.job_id
    from biris.experiments.sweep import Job

    assert Job(a.kind, a.params, a.seeds, a.label, "2").job_id != a.job_id


def test_overrides():
    s = apply_overrides(spec(), ["seeds=2", "mean=5", "n_metrics=1", "name=other"])
    sw = expand(s)
    assert sw.name == "other" and len(sw.jobs) == 1
    assert sw.jobs[0].params["mean"] == 5 and sw.jobs[0].params["n_metrics"] == 1
    s = apply_overrides(spec(), ["mean=[1.0, 2.0]"])
    assert len(expand(s).jobs) == 2 * 2
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(spec(), ["seeds"])


def test_a_sweep_loaded_with_overrides_stores_them():
    path = ROOT / "sweeps" / "smoke.toml"
    assert "set" not in load_sweep(path).spec
    sw = load_sweep(path, ["seeds=1", "sleep_s=0"])
    assert sw.spec["set"] == ["seeds=1", "sleep_s=0"] and sw.spec["seeds"] == [0]
    # the job ids are those of the same parameters without the record
    assert [j.job_id for j in sw.jobs] == [
        j.job_id for j in expand(apply_overrides(load_spec(path), ["seeds=1", "sleep_s=0"])).jobs
    ]


def test_shipped_sweeps_expand():
    counts = {
        "table1.toml": 18,
        "table2.toml": 300,
        "ablate_clip.toml": 40,
        "ablate_alpha.toml": 30,
        "smoke.toml": 6,
        "tradeoff.toml": 24,
        "grad_steps.toml": 2,
        "table1_200seeds.toml": 72,
    }
    for name, n in counts.items():
        assert len(load_sweep(ROOT / "sweeps" / name).jobs) == n, name
    for path in (ROOT / "sweeps" / "reduced").glob("*.toml"):
        assert load_sweep(path).jobs, path


def test_malformed_toml_names_line_and_column(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nkind = "synthetic"\nseeds = [1,\n')
    with pytest.raises(ValueError, match=r"malformed TOML.*line 3, column 12"):
        load_spec(p)
    p.write_text('name = "x"\nkind = = 3\n')
    with pytest.raises(ValueError, match=r"malformed TOML.*line 2, column 8"):
        load_spec(p)


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"seedz": 3}, r"unknown key.*'seedz'.*did you mean 'seeds'"),
        ({"fixed": {"meen": 1.0}}, r"unknown parameter.*'meen'.*did you mean 'mean'"),
        ({"kind": "synthetik"}, r"kind must be one of.*did you mean 'synthetic'"),
        ({"seeds": 0}, "seeds must be >= 1"),
        ({"seeds": [1, 1]}, "must not repeat"),
        ({"seed_group": 0}, "seed_group"),
        ({"grid": {"mean": []}}, "non-empty list"),
        ({"fixed": {"seed": 3}}, "give seeds at the top level"),
        ({"fixed": {"n_metrics": -1}}, "n_metrics"),
        ({"grid": {"mean": [0.0, float("inf")]}}, r"mean must be in \(-inf, inf\), got inf"),
        ({"fixed": {"sleep_s": float("nan")}}, r"sleep_s must be in \[0, inf\), got nan"),
        ({"layout": "fancy"}, "layout must be one of"),
        ({"name": ""}, "the sweep name must be"),
        ({"name": "../../x/pwn"}, r"the sweep name must be .*got '../../x/pwn'"),
        ({"name": ".hidden"}, r"not starting with '\.'"),
    ],
)
def test_bad_input_is_named(bad, message):
    with pytest.raises(ValueError, match=message):
        expand(spec(**bad))


def test_mujoco_params_are_checked_before_any_work():
    base = {"name": "m", "kind": "mujoco", "fixed": {"env": "InvertedPendulum-v5"}}
    with pytest.raises(ValueError, match="biris_alpha"):
        expand({**base, "grid": {"biris_alpha": [-1.0]}})
    with pytest.raises(ValueError, match="registered Gymnasium task"):
        expand({**base, "fixed": {"env": "NoSuchEnv-v0"}})
    with pytest.raises(ValueError, match="did you mean 'biris_beta'"):
        expand({**base, "grid": {"biris_bta": [-1.0]}})
    with pytest.raises(ValueError, match="consecutive seeds"):
        expand({**base, "seeds": [0, 2], "seed_group": 2})
    with pytest.raises(ValueError, match="batch_size"):
        expand({**base, "fixed": {"env": "InvertedPendulum-v5", "warmup": 10}})


def test_the_minigrid_kind_keeps_its_former_name_in_files_and_job_ids():
    """The kind once named table1 is minigrid now: a sweep file that gives the old name
    still expands, to the same jobs, and every job id hashes the old name, so the jobs a
    store holds stay done."""
    import json

    from biris.experiments.kinds import current_name, get_kind
    from biris.experiments.sweep import job_hash

    new = expand({"name": "t", "kind": "minigrid", "seeds": 1})
    old = expand({"name": "t", "kind": "table1", "seeds": 1})
    assert new.kind == old.kind == "minigrid" and {j.kind for j in old.jobs} == {"minigrid"}
    assert [j.job_id for j in new.jobs] == [j.job_id for j in old.jobs]
    (job,) = new.jobs
    assert job.job_id == job_hash("table1", job.params, job.seeds, job.version)
    assert json.loads(json.dumps(job.to_json()))["kind"] == "minigrid"
    assert type(get_kind("table1")) is type(get_kind("minigrid"))
    assert current_name("table1") == "minigrid" and current_name("mujoco") == "mujoco"
    with pytest.raises(ValueError, match="did you mean 'minigrid'"):
        expand({"name": "t", "kind": "minigird"})


def test_a_store_names_a_kind_by_its_name_now(tmp_path):
    """A store written before the rename holds table1 in its kind columns: read back, the
    jobs and the sweep name the kind minigrid; the rows themselves stay as stored."""
    from biris.experiments.store import Store

    sw = expand({"name": "t", "kind": "minigrid", "seeds": 1})
    with Store(tmp_path / "s.db") as st:
        st.add_sweep(sw)
        for table in ("jobs", "sweeps"):
            st.db.execute(f"UPDATE {table} SET kind = 'table1'")
        st.db.commit()
        assert [j["kind"] for j in st.jobs("t")] == ["minigrid"]
        assert [s["kind"] for s in st.sweeps()] == ["minigrid"]
        assert st.rows("jobs", ["kind"]) == [("table1",)]  # what an export writes
        st.add_sweep(sw)  # the same sweep again: its job is the one stored
        assert st.rows("jobs", ["job_id"]) == [(sw.jobs[0].job_id,)]


def test_table1_params_are_checked():
    base = {"name": "t", "kind": "minigrid"}
    with pytest.raises(ValueError, match="Supported task ids"):
        expand({**base, "fixed": {"task": "MiniGrid-Nope-v0"}})
    with pytest.raises(ValueError, match="methods must be"):
        expand({**base, "fixed": {"methods": ["PG+XYZ"]}})
    with pytest.raises(ValueError, match="recipe must be one of"):
        expand({**base, "fixed": {"recipe": "fancy"}})
    with pytest.raises(ValueError, match="checkpoints go with recipe = 'paper'"):
        expand({**base, "fixed": {"recipe": "tradeoff", "checkpoints": [1, 2]}})
    with pytest.raises(ValueError, match="increasing"):
        expand({**base, "fixed": {"checkpoints": [5, 2]}})
    # parameters a recipe does not read stay out of its jobs' ids
    paper = expand({**base}).jobs[0].params
    assert "alphas" not in paper and "checkpoints" not in paper
    tr = expand({**base, "fixed": {"recipe": "tradeoff"}}).jobs[0].params
    assert "methods" not in tr and tr["alphas"][0] == 0.0
    sw = expand({**base, "fixed": {"methods": ["PG+IS"]}, "grid": {"m": [30, 40]}})
    assert [j.label for j in sw.jobs] == [
        "MiniGrid-Empty-5x5-v0 m=30",
        "MiniGrid-Empty-5x5-v0 m=40",
    ]


def test_committed_jobs_keep_their_ids():
    """A job finished and exported must keep its id under the current code: a new config
    field that entered the id would make every sweep rerun its finished jobs."""
    import csv
    import json

    from biris.experiments.kinds import current_name, get_kind
    from biris.experiments.sweep import Job

    with open(ROOT / "docs/results/store/jobs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows
    for row in rows:
        kind = get_kind(row["kind"])  # a kind renamed since is found by its former name
        params = kind.normalise(json.loads(row["params"]))
        seeds = tuple(json.loads(row["seeds"]))
        # as a sweep makes it: the kind's name now, hashed by its hashed_name
        job = Job(current_name(row["kind"]), params, seeds, "", row["version"], kind.hashed_name)
        assert job.job_id == row["job_id"], (row["kind"], row["label"])


def test_committed_sweep_files_still_hold_their_finished_jobs():
    """Each sweep file of sweeps/ whose sweep the committed store holds expands to the job
    ids stored for it: a changed default (such as the warm-up's) must not turn finished
    jobs into new ones (the files set such values explicitly)."""
    import csv

    with open(ROOT / "docs/results/store/sweep_jobs.csv", newline="") as f:
        stored: dict[str, set] = {}
        for row in csv.DictReader(f):
            stored.setdefault(row["sweep"], set()).add(row["job_id"])
    checked = 0
    for path in sorted((ROOT / "sweeps").rglob("*.toml")):
        sweep = load_sweep(path)
        if sweep.name in stored:
            assert stored[sweep.name] <= {j.job_id for j in sweep.jobs}, path.name
            checked += 1
    assert checked >= 10


def test_reduced_100k_sweeps_share_the_table2_jobs():
    space = load_sweep(ROOT / "sweeps/reduced/sac_biris_space_100k.toml")
    table2 = load_sweep(ROOT / "sweeps/reduced/table2_100k.toml")
    labels = {j.job_id: j.label for j in space.jobs}
    assert set(labels.values()) == {
        "sac",
        "sac+biris",
        "sac+biris (pre-tanh)",
        "sac+biris (no clip)",
    }
    for label in ("sac", "sac+biris"):  # SAC and the paper's formula: the table2 jobs
        shared = {j.job_id for j in table2.jobs if j.label == label}
        assert shared == {i for i, lab in labels.items() if lab == label}, label
    assert len(space.jobs) == 40
    # the HalfCheetah half of table2-100k, job for job
    hc = load_sweep(ROOT / "sweeps/reduced/table2_halfcheetah_100k.toml")
    assert {j.job_id for j in hc.jobs} == {
        j.job_id for j in table2.jobs if j.params["env"] == "HalfCheetah-v5"
    }
    assert len(hc.jobs) == 20
    # C8 at 100k: the uniform-replay jobs are table2-100k's, so only the PER runs are new
    per = load_sweep(ROOT / "sweeps/reduced/table2_per_100k.toml")
    for label in ("sac", "td3"):
        assert {j.job_id for j in per.jobs if j.label == label} == {
            j.job_id for j in table2.jobs if j.label == label
        }, label
    assert sorted({j.label for j in per.jobs}) == ["sac", "sac+per", "td3", "td3+per"]
    assert len(per.jobs) == 40


def test_reduced_200k_sweeps_share_the_table2_jobs():
    table2 = load_sweep(ROOT / "sweeps/reduced/table2_200k.toml")
    td3 = load_sweep(ROOT / "sweeps/reduced/table2_td3_200k.toml")
    assert len(table2.jobs) == 40 and len(td3.jobs) == 20
    assert {j.job_id for j in td3.jobs} == {
        j.job_id for j in table2.jobs if j.label.startswith("td3")
    }
    assert all(j.params["steps"] == 200_000 for j in table2.jobs)
    sac = load_sweep(ROOT / "sweeps/reduced/table2_sac_200k.toml")
    assert len(sac.jobs) == 20
    assert {j.job_id for j in sac.jobs} == {
        j.job_id for j in table2.jobs if j.label.startswith("sac")
    }
    # whole seeds first: each seed's four jobs (two tasks x two variants) run before the next
    assert [j.seeds[0] for j in sac.jobs] == [s for s in range(5) for _ in range(4)]
    hc = load_sweep(ROOT / "sweeps/reduced/table2_halfcheetah_td3_200k.toml")
    assert {j.job_id for j in hc.jobs} == {
        j.job_id for j in td3.jobs if j.params["env"] == "HalfCheetah-v5"
    }


def test_an_override_sets_a_key_of_one_variant():
    two = spec(variant=[{"label": "a"}, {"label": "b", "n_metrics": 1}])
    out = apply_overrides(two, ["variant2.n_metrics=3", "variant1.mean=5.0"])
    assert out["variant"] == [{"label": "a", "mean": 5.0}, {"label": "b", "n_metrics": 3}]
    assert two["variant"][1] == {"label": "b", "n_metrics": 1}  # the given spec is kept
    for bad, said in [
        ("variant3.n_metrics=1", "--set variant3.n_metrics: the sweep has 2 [[variant]]"),
        ("variant0.n_metrics=1", "--set variant0.n_metrics: the sweep has 2 [[variant]]"),
    ]:
        with pytest.raises(ValueError, match=re.escape(said)):
            apply_overrides(two, [bad])
    with pytest.raises(ValueError, match=re.escape("the sweep has 0 [[variant]] table(s)")):
        apply_overrides(spec(), ["variant1.mean=1"])


def test_an_override_is_read_back_as_the_value_it_was_written_from():
    from biris.experiments.overrides import format_override

    values = [0.1, 1e-05, float("inf"), -0.0, 3, True, "pre-tanh", 'a"b\\c\x7f\x01é', [1e-05, 2]]
    for value in [*values, ("MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0"), (64, 64)]:
        text = format_override("key", value)
        got = apply_overrides({}, [text])["fixed"]["key"]
        assert got == (list(value) if isinstance(value, tuple) else value), text
        assert type(got) is (list if isinstance(value, tuple) else type(value)), text
