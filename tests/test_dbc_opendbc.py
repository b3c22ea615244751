"""Every DBC file of opendbc loads (strictly, leniently with the rejected messages named, or after repairs).

The files are a copy of opendbc commit 7343a66d (tests/data/opendbc/README.md), so no network is needed.
Each outcome is checked against cantools on its own: a "strict" file loads strictly in cantools, a "lenient"
one only leniently, a "repaired" one not at all as written - so the table never overstates a repair.
"""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

from estimatord.config.context import LoadContext
from estimatord.io.dbc import DbcFile, parse_dbc_text, read_dbc
from estimatord.io.dbc_repair import repair_dbc_text
from estimatord.io.dbc_survey import counts, format_table, survey

OPENDBC = Path(__file__).resolve().parent / "data" / "opendbc"
N_OPENDBC_FILES = 57  # the checked-in DBCs of opendbc/dbc/ at that commit


def _cantools_outcome(path: Path) -> str:
    for strict, outcome in ((True, "strict"), (False, "lenient")):
        try:
            cantools.database.load_file(str(path), strict=strict)
            return outcome
        except Exception:  # cantools raises many kinds; any is a refusal here
            continue
    return "refused"


def _loaded(name: str) -> DbcFile:
    loaded = read_dbc(OPENDBC / name)
    assert not isinstance(loaded, str), loaded
    return loaded


def test_every_opendbc_file_loads_and_the_table_says_how(capsys: pytest.CaptureFixture[str]) -> None:
    paths = sorted(OPENDBC.glob("*.dbc"))
    assert len(paths) == N_OPENDBC_FILES
    rows = survey(paths)
    with capsys.disabled():
        print("\n" + format_table(rows))
    total = counts(rows)
    assert total["refused"] == 0, [r for r in rows if r.outcome == "refused"]
    assert total["repaired"] > 0 and total["lenient"] > 0  # the copy still holds the defective files
    for row in rows:
        cantools_says = _cantools_outcome(OPENDBC / row.name)
        expected = "refused" if row.outcome == "repaired" else row.outcome
        assert cantools_says == expected, row
        if row.outcome != "strict":
            assert row.detail, row  # every leniency and repair is described


def test_overlapping_signals_named_with_the_message() -> None:
    loaded = _loaded("vw_mqb.dbc")
    assert loaded.outcome == "lenient"
    assert list(loaded.rejected) == ["PLA_01"]
    assert "PLA_Bremsmoment" in loaded.rejected["PLA_01"] and "overlapping" in loaded.rejected["PLA_01"]


def test_extended_id_without_its_flag_is_read_as_extended_with_its_value_table() -> None:
    cusw = _loaded("chrysler_cusw.dbc")
    assert cusw.outcome == "repaired"
    bsm = cusw.database.get_message_by_name("BSM_LEFT")
    assert bsm.is_extended_frame and bsm.frame_id == 103596083
    assert cusw.database.decode_message(103596083, bytes(8))["LEFT_DETECTED"] == 0
    assert any("BSM_LEFT" in r and "extended" in r for r in cusw.repairs)
    gm = _loaded("gm_global_a_lowspeed.dbc")
    door = gm.database.get_message_by_name("DriverDoorStatus")
    assert door.is_extended_frame and door.frame_id == 274923520
    # The VAL_ entry names the message by its ID as written: it moved with the repaired ID.
    choices = door.get_signal_by_name("DriverDoorOpened").choices
    assert choices is not None and {int(k): str(v) for k, v in choices.items()} == {1: "Opened", 0: "Closed"}


def test_an_id_no_can_frame_can_have_is_left_out_and_the_rest_kept() -> None:
    text = (OPENDBC / "toyota_2017_ref_pt.dbc").read_text(encoding="cp1252")
    written = text.count("\nBO_ ")
    loaded = _loaded("toyota_2017_ref_pt.dbc")
    left_out = [r for r in loaded.repairs if "left out" in r]
    assert any("BDB1F01_14" in r for r in left_out)
    names = {m.name for m in loaded.database.messages}
    assert "BDB1F01_14" not in names
    assert len(loaded.database.messages) == written - len(left_out)


def test_names_that_begin_with_a_digit_are_prefixed_and_found_by_either_name(tmp_path: Path) -> None:
    mazda = _loaded("mazda_2017.dbc")
    assert mazda.renamed["2017_5"] == "_2017_5"
    assert mazda.database.get_message_by_name("_2017_5").frame_id == 1275
    psa = _loaded("psa_aee2010_r3.dbc")
    assert psa.renamed["0_COUNTER"] == "_0_COUNTER"
    ctx = LoadContext("test.yaml", tmp_path)
    ctx.load_dbcs([str(OPENDBC / "psa_aee2010_r3.dbc")])
    assert not ctx.errors, ctx.errors
    msg = ctx.find_message("STEERING_ALT", "k")
    assert msg is not None
    sig = ctx.find_signal(msg, "0_COUNTER", "k")  # as the DBC writes it
    assert sig is not None and sig.name == "_0_COUNTER"
    assert any("0_COUNTER" in w and "_0_COUNTER" in w for w in ctx.warnings)


def test_a_value_table_for_a_missing_signal_is_dropped_and_the_others_kept() -> None:
    tesla = _loaded("tesla_can.dbc")
    assert any("UI_mapSpeedLimit " in r and "dropped" in r for r in tesla.repairs)
    units = tesla.database.get_message_by_frame_id(760).get_signal_by_name("UI_mapSpeedLimitUnits")
    assert units.choices is not None and str(units.choices[1]) == "KPH"


def test_a_statement_without_its_semicolon_is_closed() -> None:
    radar = _loaded("toyota_radar_dsu_tssp.dbc")
    assert radar.database.get_message_by_name("CLUSTER_F").frame_id == 1664
    assert any("Front target" in r and "';'" in r for r in radar.repairs)


def test_repairs_leave_comment_strings_alone() -> None:
    text = (
        'VERSION ""\n\nBU_: A\n\n'
        "BO_ 4096 Wide: 8 A\n SG_ 1st : 0|8@1+ (1,0) [0|255] \"\" A\n\n"
        'CM_ BO_ 4096 "the first signal\nBO_ 4096 is no statement, 1st no name";\n'
        'VAL_ 4096 1st 0 "off" 1 "on" ;\n'
    )
    fixed = repair_dbc_text(text)
    assert 'CM_ BO_ 2147487744 "the first signal\nBO_ 4096 is no statement, 1st no name";' in fixed.text
    assert 'VAL_ 2147487744 _1st 0 "off"' in fixed.text
    db = cantools.database.load_string(fixed.text, strict=True)
    assert isinstance(db, cantools.database.can.Database)
    msg = db.get_message_by_name("Wide")
    assert msg.is_extended_frame and msg.frame_id == 4096 and msg.comment.startswith("the first signal")
    assert len(fixed.repairs) == 2


def test_a_repair_that_would_clash_is_not_made() -> None:
    text = (
        'VERSION ""\n\nBU_: A\n\n'
        "BO_ 4096 Short: 8 A\n SG_ S : 0|8@1+ (1,0) [0|255] \"\" A\n\n"
        "BO_ 2147487744 Long: 8 A\n SG_ L : 0|8@1+ (1,0) [0|255] \"\" A\n\n"
    )
    assert repair_dbc_text(text).repairs == []
    refusal = parse_dbc_text(Path("clash.dbc"), text)
    assert isinstance(refusal, str) and "clash.dbc" in refusal and "more than 11 bits" in refusal
