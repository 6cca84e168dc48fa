"""The ``satpose`` entry point: bad input is one line and exit code 2; with
SATPOSE_DEBUG=1 the traceback comes first and the exit code stays 2."""

from __future__ import annotations

import sys

import pytest


def _main(monkeypatch, capsys, debug: str | None, *args: str) -> tuple[int, str]:
    from satpose.cli import main

    monkeypatch.setattr(sys, "argv", ["satpose", *args])
    if debug is None:
        monkeypatch.delenv("SATPOSE_DEBUG", raising=False)
    else:
        monkeypatch.setenv("SATPOSE_DEBUG", debug)
    with pytest.raises(SystemExit) as e:
        main()
    return int(e.value.code), capsys.readouterr().err


def test_bad_input_exits_2_with_and_without_debug(tmp_path, monkeypatch, capsys):
    args = ("evaluate", str(tmp_path / "nowhere"), str(tmp_path))
    want = f"error: {tmp_path / 'nowhere'}: no such run folder or shipped model"
    code, err = _main(monkeypatch, capsys, None, *args)
    assert code == 2 and err.startswith(want) and len(err.strip().splitlines()) == 1
    code, err = _main(monkeypatch, capsys, "0", *args)  # 0: off
    assert code == 2 and "Traceback" not in err
    code, err = _main(monkeypatch, capsys, "1", *args)
    assert code == 2
    assert err.startswith("Traceback (most recent call last)") and "SatposeError" in err
    assert err.strip().splitlines()[-1].startswith(want)


def test_debug_traceback_masks_a_url_password(tmp_path, monkeypatch, capsys):
    code, err = _main(monkeypatch, capsys, "1", "evaluate", "postgresql://u:s3cret@db/x", "d")
    assert code == 2 and "s3cret" not in err and "u:***@db" in err
