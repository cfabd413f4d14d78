"""Numbers in request bodies are strict and finite, free-form collections are bounded, and a 422 names the
field without echoing what was sent (docs/safety.md, "Accounts and input")."""

from __future__ import annotations

import json

import pytest

from fesdash.config import SettingsError, load_settings


def test_max_body_bytes_setting_defaults_to_one_mebibyte_and_refuses_nonsense(monkeypatch):
    assert load_settings().max_body_bytes == 1048576
    monkeypatch.setenv("FESDASH_MAX_BODY_BYTES", "2048")
    assert load_settings().max_body_bytes == 2048
    for bad in ("0", "-1", "lots", "1.5"):
        monkeypatch.setenv("FESDASH_MAX_BODY_BYTES", bad)
        with pytest.raises(SettingsError, match="FESDASH_MAX_BODY_BYTES"):
            load_settings()


# -- numbers are strict and finite -----------------------------------------------------------------------
#: (method, path template, body with the field, the field) for every numeric field of a request body.
NUMERIC_FIELDS = [
    ("POST", "/api/sessions/{sid}/limits", {}, "clinician_cap"),
    ("POST", "/api/sessions/{sid}/limits", {}, "force_cap_n"),
    ("POST", "/api/sessions/{sid}/limits", {}, "max_stimulation_s"),
    ("POST", "/api/sessions/{sid}/max-voltage-test", {}, "start"),
    ("POST", "/api/sessions/{sid}/max-voltage-test", {}, "step"),
    ("POST", "/api/sessions/{sid}/max-voltage-test", {}, "step_duration_s"),
    ("POST", "/api/sessions/{sid}/max-voltage-test", {}, "ceiling"),
    ("POST", "/api/sessions/{sid}/tracking", {"reference": {"kind": "step", "amplitude": 5}}, "duration_s"),
    ("POST", "/api/simulate", {"session_id": 1, "reference": {"kind": "step", "amplitude": 5}}, "duration_s"),
]
INT_FIELDS = [
    ("POST", "/api/simulate", {"session_id": 1, "reference": {"kind": "step", "amplitude": 5}}, "seed"),
    ("POST", "/api/simulate", {"reference": {"kind": "step", "amplitude": 5}}, "session_id"),
    ("POST", "/api/tune", {}, "session_id"),
    ("POST", "/api/participants", {"code": "P-9"}, "birth_year"),
    ("PATCH", "/api/participants/{pid}", {}, "birth_year"),
    ("PATCH", "/api/trials/1", {}, "pain_rating"),
    ("POST", "/api/sessions", {}, "participant_id"),
]
NOT_FINITE = ["NaN", "Infinity", "-Infinity"]
#: Sent as raw JSON text; the sentinel digits must not come back in the answer.
NOT_A_NUMBER = ["true", "false", '"7345.5"', '"7345"', "[7345]", '{"v": 7345}']


@pytest.fixture()
def ids(api, clinician):
    pid = clinician.post("/api/participants", json={"code": "NUM-1"}).json()["id"]
    from fesdash.store.repositories import sessions as srepo

    with api.ctx.session_factory() as db:
        s = srepo.create_session(db, pid, "virtual", None, None)
        db.commit()
        return {"pid": pid, "sid": s.id}


def _send(client, method: str, path: str, body: dict, field: str, raw_value: str):  # noqa: ANN001
    text = json.dumps(body)[:-1] + (", " if body else "") + f'"{field}": {raw_value}}}'
    return client.request(method, path, content=text, headers={"Content-Type": "application/json"})


def _assert_names_the_field(r, field: str, *forbidden: str) -> None:  # noqa: ANN001
    assert r.status_code == 422, (field, r.status_code, r.text)
    detail = r.json()["detail"]
    assert any(e["loc"][-1] == field for e in detail), detail
    for e in detail:
        assert set(e) == {"loc", "msg", "type"}, e  # FastAPI's shape, without the input
    for text in forbidden:
        assert text not in r.text, (text, r.text)


@pytest.mark.parametrize(("method", "path", "body", "field"), NUMERIC_FIELDS)
def test_float_fields_refuse_non_finite_and_non_numbers_naming_the_field(clinician, ids, method, path, body,
                                                                         field):
    for raw in NOT_FINITE + NOT_A_NUMBER:
        r = _send(clinician, method, path.format(**ids), body, field, raw)
        _assert_names_the_field(r, field, "7345", "NaN", "Infinity")


@pytest.mark.parametrize(("method", "path", "body", "field"), INT_FIELDS)
def test_integer_fields_refuse_floats_bools_and_strings_naming_the_field(clinician, ids, method, path, body,
                                                                         field):
    for raw in NOT_FINITE + NOT_A_NUMBER + ["1950.5", "1950.0"]:
        r = _send(clinician, method, path.format(**ids), body, field, raw)
        _assert_names_the_field(r, field, "7345", "1950.5", "NaN", "Infinity")


def test_json_integers_are_still_numbers_where_floats_are_expected(clinician, ids):
    from fesdash.api.schemas.sessions import LimitsIn, MaxVoltageTestIn, TrackingIn

    limits = LimitsIn.model_validate_json('{"clinician_cap": 50, "max_stimulation_s": 600}')
    assert limits.clinician_cap == 50.0 and limits.max_stimulation_s == 600.0
    assert MaxVoltageTestIn.model_validate_json('{"start": 10, "step": 5}').step == 5.0
    tracking = TrackingIn.model_validate_json('{"reference": {"kind": "step"}, "duration_s": 20}')
    assert tracking.duration_s == 20.0
    r = clinician.post(f"/api/sessions/{ids['sid']}/limits", json={"clinician_cap": 50})
    assert r.status_code != 422, r.text  # refused for want of a station, not for the number
    r = clinician.post("/api/participants", json={"code": "NUM-2", "birth_year": 1950})
    assert r.status_code == 201 and r.json()["birth_year"] == 1950


def test_the_checklist_is_confirmed_with_booleans_only(clinician, ids):
    path = f"/api/sessions/{ids['sid']}/checklist"
    for raw in ("1", '"true"', '"yes"'):
        _assert_names_the_field(_send(clinician, "POST", path, {}, "confirmed", raw), "confirmed")
    r = _send(clinician, "POST", path, {"confirmed": True}, "items", '{"consent": 1}')
    _assert_names_the_field(r, "consent")


# -- free-form collections are bounded, and NaN hides nowhere ----------------------------------------------

def test_free_form_collections_have_bounds(clinician, ids):
    sid = ids["sid"]
    items = {f"item{i}": True for i in range(33)}
    r = clinician.post(f"/api/sessions/{sid}/checklist", json={"confirmed": True, "items": items})
    _assert_names_the_field(r, "items")
    long_key = {"x" * 5000: True}
    r = clinician.post(f"/api/sessions/{sid}/checklist", json={"confirmed": True, "items": long_key})
    assert r.status_code == 422 and "items" in r.text and "x" * 100 not in r.text  # a key is cut short
    params = {f"k{i}": 1.0 for i in range(65)}
    r = clinician.post(f"/api/sessions/{sid}/tracking", json={
        "controller": {"name": "pid", "parameters": params}, "reference": {"kind": "step"}, "duration_s": 5})
    _assert_names_the_field(r, "parameters")
    r = clinician.post(f"/api/sessions/{sid}/tracking", json={"controller": "c" * 65, "reference": {},
                                                               "duration_s": 5})
    assert r.status_code == 422 and "c" * 65 not in r.text
    r = clinician.post("/api/sessions", json={"participant_id": ids["pid"], "virtual_participant": "v" * 65})
    assert r.status_code == 422 and "v" * 65 not in r.text
    deep: dict = {}
    node = deep
    for _ in range(10):
        node["a"] = {}
        node = node["a"]
    r = clinician.post("/api/simulate", json={"model": deep, "reference": {"kind": "step"}})
    _assert_names_the_field(r, "model")
    assert "nested" in r.text


@pytest.mark.parametrize(("path", "body", "field"), [
    ("/api/sessions/{sid}/tracking", '{"reference": {"kind": "step", "amplitude": NaN}, "duration_s": 5}',
     "reference"),
    ("/api/sessions/{sid}/tracking", '{"controller": {"name": "pid", "parameters": {"kp": Infinity}}, '
     '"reference": {"kind": "step"}, "duration_s": 5}', "parameters"),
    ("/api/simulate", '{"model": {"irc": {"coefficients": [1, -Infinity]}}, "reference": {"kind": "step"}}',
     "model"),
    ("/api/sessions", '{"participant_id": 1, "virtual_participant": {"tau": NaN}}', "virtual_participant"),
])
def test_nan_inside_free_form_json_is_refused_naming_the_field(clinician, ids, path, body, field):
    r = clinician.post(path.format(**ids), content=body, headers={"Content-Type": "application/json"})
    _assert_names_the_field(r, field, "NaN", "Infinity")
    assert "finite" in r.text


# -- 422 answers --------------------------------------------------------------------------------------------

def test_a_422_never_echoes_what_was_sent(api, admin, clinician):
    secret = "Secret-Pass!"  # 12 characters but refused: the answer must not repeat it
    r = admin.post("/api/users", json={"username": "nurse", "password": "s3cr3t", "role": "clinician"})
    assert r.status_code == 422 and "s3cr3t" not in r.text
    r = admin.post("/api/users", json={"username": "nurse", "password": secret, "role": "nobody-role"})
    assert r.status_code == 422 and "nobody-role" not in r.text and secret not in r.text
    r = clinician.post("/api/participants", json={"code": "Jane Doe 1961-04-02"})  # identity in the code
    assert r.status_code == 422 and "Jane" not in r.text and r.json()["detail"][0]["loc"] == ["body", "code"]
    r = clinician.post("/api/participants", content="{not json",
                       headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and "not json" not in r.text
    r = clinician.post("/api/participants", json={"code": "P-1", "z" * 5000: 1})
    assert r.status_code == 422 and len(r.text) < 1000  # an unknown key is named, cut short


def test_validation_errors_keep_fastapis_shape_without_input():
    from fesdash.api.schemas.common import validation_errors

    out = validation_errors([{"type": "finite_number", "loc": ("body", "x", 0), "msg": "Input should be a "
                              "finite number", "input": float("nan"), "ctx": {"error": ValueError("x")}},
                             {"type": "value_error", "loc": ("body", "y" * 500), "msg": "Value error, nope"}])
    json.dumps(out, allow_nan=False)  # always serialisable
    assert out[0] == {"loc": ["body", "x", 0], "msg": "Input should be a finite number",
                      "type": "finite_number"}
    assert out[1]["msg"] == "nope" and len(out[1]["loc"][1]) < 100
