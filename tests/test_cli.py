"""The top-level CLI: every command is wired, and usage errors exit 2."""

import pytest

from smartweldd.cli import COMMANDS, _module, main


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_its_module(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    mod = _module(name)
    assert callable(mod.add_arguments) and callable(mod.run)
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    assert "usage: smartweldd " + name in capsys.readouterr().out


def test_unknown_command_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["weld-everything"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_missing_file_exits_2_naming_it(capsys: pytest.CaptureFixture[str], tmp_path) -> None:  # type: ignore[no-untyped-def]
    missing = tmp_path / "nope.csv"
    assert main(["process", str(missing)]) == 2
    assert "nope.csv" in capsys.readouterr().err
