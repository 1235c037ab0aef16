"""Download names: a profile's CSV downloads whatever its name (non-Latin-1 text, bidi
controls, quotes: RFC 5987 ``filename*``), and no name ever names a directory."""

from __future__ import annotations

from urllib.parse import unquote

import pytest

from helpers.api_builders import profile_body

P = "/api/v1/profiles"


@pytest.mark.parametrize("name", ["阀门 DN100", "Клапан", "valve 😀", "a\u202eb", 'q"uote;x'])
def test_a_profile_csv_downloads_whatever_its_name(client, name):
    r = client.post(P, json=profile_body(name=name))
    assert r.status_code == 201, r.text
    csv = client.get(f"{P}/{r.json()['id']}/csv")
    assert csv.status_code == 200
    disposition = csv.headers["content-disposition"]
    assert disposition.isascii()
    assert unquote(disposition.split("filename*=UTF-8''")[1]) == f"{name}-v1.csv"


@pytest.mark.parametrize("name", ["../../etc/passwd", "a/b\\c", "..\\..\\boot.ini"])
def test_a_download_name_never_names_a_directory(client, name):
    """Issue 14, item 8: ``/`` was kept in the plain ``filename=`` (``\\`` was replaced)."""
    r = client.post(P, json=profile_body(name=name))
    assert r.status_code == 201, r.text
    disposition = client.get(f"{P}/{r.json()['id']}/csv").headers["content-disposition"]
    plain = disposition.split('filename="')[1].split('"')[0]
    extended = unquote(disposition.split("filename*=UTF-8''")[1])
    for shown in (plain, extended):
        assert "/" not in shown and "\\" not in shown, disposition
    assert extended == name.replace("/", "_").replace("\\", "_") + "-v1.csv"
