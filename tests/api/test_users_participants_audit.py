from __future__ import annotations

from fesdash.store.repositories import participants as prepo
from fesdash.store.repositories import sessions as srepo
from fesdash.store.repositories import trials as trepo


def test_users_admin_only_create_list_patch(api, admin, clinician):
    assert clinician.get("/api/users").status_code == 403
    r = admin.post("/api/users", json={"username": "nurse", "password": "ward-7-nights", "role": "clinician"})
    assert r.status_code == 201 and r.json()["role"] == "clinician"
    uid = r.json()["id"]
    assert admin.post("/api/users", json={"username": "nurse", "password": "ward-7-nights",
                                          "role": "clinician"}).status_code == 409
    r = admin.post("/api/users", json={"username": "x", "password": "short", "role": "clinician"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "password"
    r = admin.post("/api/users", json={"username": "y", "password": "ward-7-nights", "role": "root"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "role"
    assert {u["username"] for u in admin.get("/api/users").json()} == {"admin", "clin", "nurse"}
    assert admin.get(f"/api/users/{uid}").json()["username"] == "nurse"
    assert admin.get("/api/users/9999").status_code == 404
    nurse = api.login("nurse", "ward-7-nights")
    r = admin.patch(f"/api/users/{uid}", json={"is_active": False})
    assert r.status_code == 200 and r.json()["is_active"] is False
    assert nurse.get("/api/auth/me").status_code == 401  # deactivation ends the log-in at once
    r = api.client.post("/api/auth/login", json={"username": "nurse", "password": "ward-7-nights"})
    assert r.status_code == 401
    r = admin.patch(f"/api/users/{uid}", json={"role": "admin", "is_active": True,
                                               "password": "another-pass"})
    assert r.json()["role"] == "admin"
    assert api.login("nurse", "another-pass").get("/api/auth/me").json()["role"] == "admin"


def test_last_admin_cannot_be_demoted(api, admin):
    me = admin.get("/api/auth/me").json()
    r = admin.patch(f"/api/users/{me['id']}", json={"role": "clinician"})
    assert r.status_code == 409 and "last active administrator" in r.json()["detail"]


def test_participants_create_list_search_edit_conflicts(api, clinician):
    r = clinician.post("/api/participants", json={"code": "P-001", "side": "left", "birth_year": 1960,
                                                  "condition": "stroke", "identity": {"full_name": "Jane"}})
    assert r.status_code == 201
    p = r.json()
    assert p["code"] == "P-001" and p["has_identity"] and "identity" not in p and "Jane" not in r.text
    assert clinician.post("/api/participants", json={"code": "P-001"}).status_code == 409
    r = clinician.post("/api/participants", json={"code": "bad code!"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "code"
    r = clinician.post("/api/participants", json={"code": "P-2", "colour": "red"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "colour"
    for i in range(3):
        clinician.post("/api/participants", json={"code": f"Q-{i}"})
    page = clinician.get("/api/participants", params={"limit": 2, "offset": 1}).json()
    assert page["total"] == 4 and len(page["items"]) == 2 and page["limit"] == 2
    assert [x["code"] for x in clinician.get("/api/participants?search=p-0").json()["items"]] == ["P-001"]
    r = clinician.patch(f"/api/participants/{p['id']}", json={"notes": "prefers mornings", "side": "right"})
    assert r.status_code == 200 and r.json()["notes"] == "prefers mornings" and r.json()["side"] == "right"
    assert clinician.patch(f"/api/participants/{p['id']}", json={"code": "Q-0"}).status_code == 409
    assert clinician.get("/api/participants/999").status_code == 404
    assert clinician.patch("/api/participants/999", json={"notes": ""}).status_code == 404


def _seed_trial(api, participant_id: int) -> int:
    with api.ctx.session_factory() as db:
        s = srepo.create_session(db, participant_id, "virtual", None, None)
        s.status = "closed"
        t = trepo.create_trial(db, s.id, "tracking", {"controller": "pid"}, None, model={"tau": 0.1})
        rows = [{"seq": i, "t_s": i * 0.01, "reference_n": 10.0, "force_n": i * 0.1, "force_x_n": 0.0,
                 "force_y_n": 0.0, "force_z_n": i * 0.1, "command": 30.0, "stimulation": 29.0, "z1": None,
                 "z2": None, "z3": None, "flags": 1} for i in range(120)]
        trepo.add_chunk(db, t.id, rows[:50])
        trepo.add_chunk(db, t.id, rows[50:])
        trepo.add_event(db, t.id, "clamp", 0.3, "ceiling", {})
        trepo.finish_trial(db, t, "completed", metrics={"max": 1.0, "mean": 0.5, "mode": 0.4, "std": 0.1,
                                                        "rmse": 0.6, "overshoot": None, "rise_time_s": None,
                                                        "settling_time_s": None, "window_s": [0.5, 1.2]})
        prepo.add_model(db, participant_id, s.id, t.id, "full", {"tau": 0.1}, {"order": 2})
        db.commit()
        return t.id


def test_participant_models_export_and_admin_delete(api, admin, clinician):
    pid = clinician.post("/api/participants", json={"code": "P1",
                                                    "identity": {"full_name": "Jane"}}).json()["id"]
    tid = _seed_trial(api, pid)
    models = clinician.get(f"/api/participants/{pid}/models").json()
    assert [m["version"] for m in models] == [1] and models[0]["identification"] == {"order": 2}
    r = clinician.get(f"/api/participants/{pid}/export")
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    body = r.json()
    assert body["identity"]["full_name"] == "Jane"
    trial = body["sessions"][0]["trials"][0]
    assert trial["id"] == tid and trial["samples"]["seq"] == list(range(120))
    assert trial["samples"]["z1"][0] is None and trial["events"][0]["kind"] == "clamp"
    assert clinician.delete(f"/api/participants/{pid}").status_code == 403
    assert admin.delete(f"/api/participants/{pid}").status_code == 204
    assert clinician.get(f"/api/participants/{pid}").status_code == 404
    assert clinician.get(f"/api/trials/{tid}").status_code == 404
    assert admin.delete(f"/api/participants/{pid}").status_code == 404
    actions = [e["action"] for e in admin.get("/api/audit").json()["items"]]
    assert "participant_deleted" in actions and "participant_exported" in actions


def test_trials_list_read_patch_samples_report(api, clinician):
    pid = clinician.post("/api/participants", json={"code": "P1"}).json()["id"]
    tid = _seed_trial(api, pid)
    page = clinician.get("/api/trials", params={"participant_id": pid, "kind": "tracking"}).json()
    assert page["total"] == 1 and page["items"][0]["id"] == tid
    assert clinician.get("/api/trials", params={"kind": "identification"}).json()["total"] == 0
    assert clinician.get("/api/trials", params={"kind": "bogus"}).status_code == 422
    t = clinician.get(f"/api/trials/{tid}").json()
    assert t["status"] == "completed" and t["sample_count"] == 120 and t["participant_code"] == "P1"
    assert t["metrics"]["rmse"] == 0.6 and t["events"][0]["kind"] == "clamp" and t["clamp_count"] == 1
    r = clinician.patch(f"/api/trials/{tid}", json={"notes": "felt fine", "pain_rating": 3})
    assert r.json()["pain_rating"] == 3 and r.json()["notes"] == "felt fine"
    r = clinician.patch(f"/api/trials/{tid}", json={"pain_rating": 11})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "pain_rating"
    csv = clinician.get(f"/api/trials/{tid}/samples?format=csv")
    assert csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.splitlines()
    comments = [x for x in lines if x.startswith("#")]
    rows = [x for x in lines if not x.startswith("#")]
    assert any("participant_code: P1" in x for x in comments) and any("units" in x for x in comments)
    assert any('"controller": "pid"' in x for x in comments) and any("model" in x for x in comments)
    assert rows[0].split(",")[:4] == ["seq", "t_s", "reference_n", "force_n"] and len(rows) == 121
    first = dict(zip(rows[0].split(","), rows[1].split(","), strict=True))
    assert first["z1"] == "" and first["flags"] == "1" and float(first["stimulation"]) == 29.0
    js = clinician.get(f"/api/trials/{tid}/samples?format=json").json()
    assert js["samples"]["seq"] == list(range(120)) and js["meta"]["participant_code"] == "P1"
    assert clinician.get(f"/api/trials/{tid}/samples?format=xml").status_code == 422
    rep = clinician.get(f"/api/trials/{tid}/report")
    assert rep.headers["content-type"].startswith("text/html")
    assert "Plotly.newPlot" in rep.text and "RMSE" in rep.text and "<script src=" not in rep.text
    assert clinician.get("/api/trials/999").status_code == 404
    assert clinician.get("/api/trials/999/samples").status_code == 404
    assert clinician.get("/api/trials/999/report").status_code == 404


def test_audit_admin_only_and_records_logins(api, admin, clinician):
    assert clinician.get("/api/audit").status_code == 403
    page = admin.get("/api/audit", params={"action": "login"}).json()
    assert page["total"] == 2 and {e["username"] for e in page["items"]} == {"admin", "clin"}


def test_every_route_but_health_login_setup_estop_needs_a_user(api):
    anonymous = ("/api/health", "/api/auth/login", "/api/auth/setup", "/api/estop")
    spec = api.client.get("/api/openapi.json").json()
    checked = 0
    for path, methods in spec["paths"].items():
        if path in anonymous:
            continue
        concrete = path.replace("{participant_id}", "1").replace("{session_id}", "1").replace(
            "{trial_id}", "1").replace("{user_id}", "1").replace("{token_id}", "1")
        for method in methods:
            r = api.client.request(method.upper(), concrete, json={})
            assert r.status_code == 401, (method, path, r.status_code)
            checked += 1
    assert checked >= 35


def test_unknown_api_path_is_json_404_and_plotly_is_served(api):
    r = api.client.get("/api/nope")
    assert r.status_code == 404 and r.json()["detail"].startswith("no such endpoint")
    js = api.client.get("/static/plotly.min.js")
    assert js.status_code == 200 and "plotly" in js.text[:2000].lower() and len(js.content) > 1_000_000
    docs = api.client.get("/docs")  # off: FastAPI's page would load Swagger UI from a CDN
    assert docs.status_code == 404 and "cdn" not in docs.text.lower()
    index = api.client.get("/")
    assert index.status_code == 200 and "text/html" in index.headers["content-type"]
