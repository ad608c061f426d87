"""One record of a run: metrics.json against its schema (nerf_lab/training/record.py), from a real run and from the kept
records of the experiments, and the report reading runs through it. (Every metrics.json any test's run leaves
in its tmp dir is checked against the schema too: conftest's ``records_fit_the_schema``.)"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from conftest import ROOT, made_up_ok_record

from nerf_lab.errors import UserInputError
from nerf_lab.training.record import SCHEMAS, check_record, read_record, schema_has
from nerf_lab.training.run import train


@pytest.fixture(scope="module")
def real_record(tmp_path_factory, scene_cache):
    from conftest import TINY, compose_train

    out = tmp_path_factory.mktemp("record") / "run"
    cfg = compose_train([*TINY, f"paths.cache_dir={scene_cache}"], out)
    cfg.trainer.fast_dev_run = True
    metrics, _ = train(cfg)
    written = json.loads((out / "metrics.json").read_text())
    return written, metrics


def test_a_real_runs_record_fits_the_schema(real_record):
    written, returned = real_record
    assert check_record(written) == []
    assert written["status"] == "ok" and set(written) <= set(SCHEMAS["ok"].__dataclass_fields__)
    assert json.loads(json.dumps(returned, default=str)) == written  # what train() returns is what it wrote


def test_each_departure_from_the_schema_is_named_where_it_is(real_record):
    record = real_record[0]

    def problems(change) -> list[str]:
        changed = copy.deepcopy(record)
        change(changed)
        return check_record(changed)

    assert problems(lambda r: r["cost"].update(steps="10")) == ["cost.steps: expected an integer, found a string"]
    assert problems(lambda r: r["cost"].update(steps=True)) == ["cost.steps: expected an integer, found true or false"]
    assert problems(lambda r: r["cost"].pop("rays_trained")) == ["cost.rays_trained: missing"]
    assert problems(lambda r: r["quality"].update(psnr=30.0)) == [
        "quality.psnr: not in the schema (Quality, nerf_lab/training/record.py)"]
    assert problems(lambda r: r["quality"]["per_view"][0].update(psnr="high")) == [
        "quality.per_view[0].psnr: expected an integer or a number or null, found a string"]
    assert problems(lambda r: r["collapse_guard"].update(last_check={"step": 1})) == [
        "collapse_guard.last_check.fg_opacity: missing", "collapse_guard.last_check.fg_psnr: missing",
        "collapse_guard.last_check.fg_background_share: missing"]
    assert problems(lambda r: r.update(status="done")) == [
        "status: expected one of ok, stopped, interrupted, failed, found 'done'"]
    # what the schema allows: an integer where a number is asked for, null where it may be null, a field with a
    # default absent (records written before it)
    assert problems(lambda r: r["cost"].update(train_wall_s=12, peak_cuda_mb=None)) == []
    assert problems(lambda r: r["cost"].pop("restarts_wall_s")) == []
    assert check_record([1, 2]) == ["expected a JSON object, found a list"]


def test_the_kept_records_of_the_experiments_fit_the_schema():
    kept = sorted((ROOT / "docs" / "runs").rglob("metrics.json"))
    if not kept:
        pytest.skip("no kept records under docs/runs")
    for path in kept:
        assert check_record(json.loads(path.read_text())) == [], path.relative_to(ROOT)


def test_reading_a_record_that_does_not_fit_is_one_line_naming_the_file_and_the_key(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    assert read_record(run) is None  # no record yet: not an error
    record = made_up_ok_record()
    assert check_record(record) == []
    (run / "metrics.json").write_text(json.dumps(record))
    assert read_record(run) == record
    del record["cost"]["steps"]
    record["cost"]["rays_per_s"] = "fast"
    (run / "metrics.json").write_text(json.dumps(record))
    with pytest.raises(UserInputError) as err:
        read_record(run)
    assert str(err.value) == (f"{run / 'metrics.json'}: not a nerf_lab run record (cost.steps: missing; "
                              "cost.rays_per_s: expected a number or null, found a string)")
    (run / "metrics.json").unlink()  # the fixture checks what is left


def test_the_report_reads_only_what_the_schema_has(tmp_path):
    from nerf_lab.tools.report import collect_runs
    from nerf_lab.tools.report.tables import BEST_KEYS, COST_ROWS, EXTRA_ROWS, QUALITY_ROWS

    keys = [row[1] for row in (*QUALITY_ROWS, *COST_ROWS, *(r for rows in EXTRA_ROWS.values() for r in rows))]
    assert keys and all(schema_has(key) for key in [*keys, *BEST_KEYS]), [k for k in keys if not schema_has(k)]
    assert schema_has("quality.test.psnr_original") and schema_has("preprocess.clipped_fraction.train")
    assert not schema_has("cost.no_such_cost") and not schema_has("quality.test.psnr.mean")
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps(made_up_ok_record(psnr=21.5)))
    (found,) = collect_runs([run])
    assert found.value("quality.test.psnr") == 21.5 and found.value("cost.teacher_render_s") is None
    with pytest.raises(KeyError, match="cost.rays_per_sec: not in the schema"):
        found.value("cost.rays_per_sec")
