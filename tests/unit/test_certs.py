"""The shipped zenoh security configs load in zenoh; the test-certificate maker fills every placeholder."""

from __future__ import annotations

import json
import subprocess

import pytest
import zenoh

from khepera.tools.cli.certs import IDENTITIES, make_test_certs, passwords, shipped_config


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    return make_test_certs(tmp_path_factory.mktemp("certs"), router_names=("DNS:robot-pc", "IP:10.0.0.2"))


@pytest.mark.parametrize("name", ["router-tls.json5", "client-tls.json5"])
def test_the_shipped_configs_load(name):
    conf = zenoh.Config.from_file(str(shipped_config(name)))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True


def test_the_router_policy_names_every_identity_and_denies_by_default():
    acl = json.loads(zenoh.Config.from_file(str(shipped_config("router-tls.json5"))).get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    subjects = {s["id"] for s in acl["subjects"]}
    assert subjects == set(IDENTITIES) - {"router"}
    drivers = {s for p in acl["policies"] if "put-wheels" in p["rules"] for s in p["subjects"]}
    assert drivers == {"learner", "operator"}
    sensors = {s for p in acl["policies"] if "put-sensors" in p["rules"] for s in p["subjects"]}
    assert sensors == {"driver", "sim"}


def _granted(acl: dict, message: str, flow: str, key: str) -> set[str]:
    """The subjects some policy gives a rule that allows ``message`` on ``flow`` with exactly ``key`` listed."""
    rules = {r["id"] for r in acl["rules"]
             if message in r["messages"] and flow in r["flows"] and key in r["key_exprs"] and r["permission"] == "allow"}
    return {s for p in acl["policies"] if rules & set(p["rules"]) for s in p["subjects"]}


def test_only_the_operator_calls_and_only_the_named_service_serves():
    acl = json.loads(zenoh.Config.from_file(str(shipped_config("router-tls.json5"))).get_json("access_control"))
    assert _granted(acl, "query", "ingress", "khepera/*/srv/**") == {"operator"}
    assert _granted(acl, "reply", "egress", "khepera/*/srv/**") == {"operator"}
    servers = {"phase": {"learner"}, "save": {"learner"}, "load": {"learner"}, "goal": {"goals"},
               "reset": {"sim", "odometry"}}
    for name, who in servers.items():
        key = f"khepera/*/srv/{name}"
        assert _granted(acl, "declare_queryable", "ingress", key) == who, name
        assert _granted(acl, "reply", "ingress", key) == who, name
        assert _granted(acl, "query", "egress", key) == who, name
    for who in ("learner", "driver", "sim", "odometry", "obstacles", "goals", "recorder"):
        assert _granted(acl, "liveliness_token", "ingress", f"khepera/*/alive/{who}") == {who}
        assert _granted(acl, "put", "ingress", f"khepera/*/stats/{who}") == {who}
    assert _granted(acl, "put", "ingress", "khepera/*/sim/**") == {"sim"}


def test_made_configs_have_no_placeholders_and_load(certs):
    for name in ["router.json5", *(f"{i}.json5" for i in IDENTITIES if i != "router")]:
        text = (certs / name).read_text()
        assert "IDENTITY" not in text and "PASSWORD" not in text and '"certs/' not in text, name
        zenoh.Config.from_file(str(certs / name))
    assert set(passwords(certs)) == set(IDENTITIES) - {"router"}


def test_certificates_carry_the_identity_and_the_router_names(certs):
    def text(name):
        return subprocess.run(["openssl", "x509", "-in", str(certs / name), "-noout", "-text"], check=True,
                              capture_output=True, text=True).stdout
    assert "Subject: CN = learner" in text("learner.pem")
    router = text("router.pem")
    assert "DNS:localhost" in router and "DNS:robot-pc" in router and "IP Address:10.0.0.2" in router
    subprocess.run(["openssl", "verify", "-CAfile", str(certs / "ca.pem"), str(certs / "learner.pem")], check=True,
                   capture_output=True)


def test_adding_an_identity_keeps_the_ca_and_the_other_passwords(certs):
    ca, before = (certs / "ca.pem").read_bytes(), passwords(certs)
    make_test_certs(certs, ("camera",))
    after = passwords(certs)
    assert (certs / "ca.pem").read_bytes() == ca and "camera" in after
    assert {k: v for k, v in after.items() if k != "camera"} == before


def test_a_bad_identity_name_fails(tmp_path):
    with pytest.raises(RuntimeError, match="bad identity"):
        make_test_certs(tmp_path, ("a b",))
