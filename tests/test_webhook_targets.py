"""Where webhooks may go (VALVERIG_WEBHOOK_ALLOWED_HOSTS): nowhere by default; named hosts
exactly; networks for addresses and for every address a name resolves to."""

from __future__ import annotations

import pytest

from valverig.config import Settings
from valverig.webhook_targets import check_url, parse_allowed


def _no_dns(host: str, port: int) -> list[str]:
    raise AssertionError("no lookup expected")


@pytest.mark.parametrize(("allowed", "url", "ok"), [
    ([], "http://127.0.0.1/h", False),
    (["ci.example.com"], "https://ci.example.com/h", True),
    (["ci.example.com"], "https://CI.Example.com./h", True),
    (["ci.example.com"], "https://evil.example.com/h", False),
    (["10.1.0.0/16"], "http://10.1.2.3:8080/h", True),
    (["10.1.0.0/16"], "http://10.2.0.1/h", False),
    (["127.0.0.1"], "http://[::1]/h", False),
    (["::1"], "http://[::1]:9000/h", True),
])
def test_allowed_hosts(allowed, url, ok):
    resolve = (lambda h, p: ["10.2.0.9"]) if "evil" in url else _no_dns
    assert (check_url(url, parse_allowed(allowed), resolve=resolve) is None) is ok


def test_a_name_is_allowed_by_a_network_only_if_all_its_addresses_are_inside():
    allowed = parse_allowed(["192.168.7.0/24"])
    assert check_url("http://rx.lab/h", allowed,
                     resolve=lambda h, p: ["192.168.7.4", "192.168.7.5"]) is None
    why = check_url("http://rx.lab/h", allowed,
                    resolve=lambda h, p: ["192.168.7.4", "10.0.0.1"])
    assert why is not None and "not among the allowed" in why

    def fails(h: str, p: int) -> list[str]:
        raise OSError("no such host")

    assert "does not resolve" in check_url("http://rx.lab/h", allowed, resolve=fails)


@pytest.mark.parametrize("entry", ["*", "*.example.com", "a b", "10.0.0.0/99"])
def test_a_bad_entry_in_the_setting_is_refused_naming_it(entry):
    with pytest.raises(ValueError, match="webhook_allowed_hosts"):
        Settings(webhook_allowed_hosts=[entry])


def test_the_setting_is_a_comma_separated_list(monkeypatch):
    monkeypatch.setenv("VALVERIG_WEBHOOK_ALLOWED_HOSTS", "ci.example.com, 10.0.0.0/8")
    assert Settings().webhook_allowed_hosts == ["ci.example.com", "10.0.0.0/8"]
