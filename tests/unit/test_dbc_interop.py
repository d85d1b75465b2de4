"""The DBC with the field's other tools: every signal commented, the attributes canmatrix's
exporters expect, conversion to ARXML/KCD/JSON/XLSX/FIBEX, and the round trips through ARXML,
KCD and JSON decode the golden log identically."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

from lcacc_ecu.can.dbc import DBC_PATH, load_database

GOLDEN_LOG = Path(__file__).resolve().parents[1] / "data" / "golden" / "s1.bus.log.gz"


def test_every_signal_and_message_has_a_comment():
    db = load_database()
    missing = [f"{m.name}.{s.name}" for m in db.messages for s in m.signals if not s.comment]
    assert missing == []
    assert all(m.comment for m in db.messages)


def test_the_attributes_exporters_read_are_defined():
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    defs = db.dbc.attribute_definitions
    for name in ("GenMsgCycleTime", "GenMsgDelayTime", "GenMsgStartDelayTime",
                 "GenMsgSendType", "GenSigStartValue"):
        assert name in defs, name
        assert defs[name].default_value is not None, name
    assert defs["GenSigStartValue"].kind == "SG_"


def sample_frames() -> list:
    """Real frames of every message kind: the s1 reference log, one per distinct payload, and
    the ECU_DIAG pages, an ECU_WEIGHTS and a braking ECU_AEB frame (the reference log leaves
    the first out and has no emergency braking)."""
    from hil.logs.replay import read_log
    from lcacc_ecu.can.contract import Contract, EcuDiagnostics
    from lcacc_ecu.core.types import AebStage, Mode, Outputs, Plan

    diag = EcuDiagnostics(compute_time_us=812, lateness_us=35, deadline_misses=2,
                          rejected={"crc": 3, "counter": 1, "dlc": 0, "range": 4, "timeout": 1,
                                    "unknown": 9},
                          input_valid_mask=0xFFF, lost_frames=5, spoofed=1,
                          implausible_mask=0x21, e2e_trips=2, sync_ignored=7)
    out_ = Outputs(mode=Mode.LCACC, a_des_mps2=-0.5, throttle_deg=0.0,
                   brake_pressure_pa=2e5, lambda_lo=0.3, lambda_ld=0.6, warning=False,
                   warning_mask=0, mss_margin_m=(1.0, 2.0, 3.0, 4.0), lane_progress=0.4,
                   solver_ok=True, solver_fallback=False, solver_iterations=5,
                   solver_time_us=90.0, valid=True, plan=Plan.FOLLOWING,
                   weights_eff=(0.3, 0.6, 0.1), aeb=AebStage.PARTIAL, aeb_demand_mps2=4.4,
                   aeb_need_mps2=3.38, ttc_s=2.3)
    weights, aeb = Contract().encode_outputs(out_, 7)[1:3]
    seen, out = set(), []
    for m in [*read_log(GOLDEN_LOG), *Contract().encode_diag(diag), weights, aeb]:
        key = (m.arbitration_id, bytes(m.data))
        if key not in seen:
            seen.add(key)
            out.append(m)
    return out


@pytest.fixture(scope="module")
def matrix():
    formats = pytest.importorskip("canmatrix.formats")
    return formats, formats.loadp_flat(str(DBC_PATH))


@pytest.mark.parametrize("ext", ["arxml", "kcd", "json", "xlsx", "xml"])  # xml: FIBEX
def test_canmatrix_exports_without_error(matrix, tmp_path, ext):
    formats, db = matrix
    out = tmp_path / f"lcacc.{ext}"
    formats.dumpp({"": db}, str(out))
    assert out.stat().st_size > 1000


def round_trip(matrix, tmp_path, ext: str) -> cantools.database.Database:
    """DBC -> canmatrix -> ``ext`` -> canmatrix -> DBC -> cantools. JSON with canconvert's
    --jsonExportAll: the default JSON export leaves out multiplexing, ranges and cycle times."""
    formats, db = matrix
    there = tmp_path / f"lcacc.{ext}"
    formats.dumpp({"": db}, str(there), jsonExportAll=True)
    back = tmp_path / "back.dbc"
    formats.dumpp({"": formats.loadp_flat(str(there))}, str(back))
    return cantools.database.load_file(str(back), strict=False)


def layout(m) -> list[tuple]:
    return [(s.name, s.start, s.length, s.is_signed, s.scale, s.offset, s.multiplexer_ids)
            for s in m.signals]


def assert_decode_identical(trip: cantools.database.Database, names: set[str], *,
                            meta: bool = True) -> None:
    """Every sampled frame of ``names`` decodes to the same values through ``trip``, whose
    layouts are the DBC's; ``meta``: also the message names and cycle times."""
    orig = load_database()
    frames = [m for m in sample_frames()
              if orig.get_message_by_frame_id(m.arbitration_id).name in names]
    assert {orig.get_message_by_frame_id(m.arbitration_id).name for m in frames} == names
    for m in frames:
        want = orig.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
        got = trip.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
        assert got == pytest.approx(want), hex(m.arbitration_id)
    for name in names:  # the layout itself, not only the sampled values
        a = orig.get_message_by_name(name)
        b = trip.get_message_by_frame_id(a.frame_id)
        assert b.length == a.length, name
        if meta:
            assert (b.name, b.cycle_time) == (a.name, a.cycle_time)
        assert layout(a) == layout(b), name


#: every message the s1 run sends (HIL_INJECT is not in its log)
SENT = {m.name for m in load_database().messages} - {"HIL_INJECT"}


def test_kcd_round_trip_decodes_identically(matrix, tmp_path):
    assert_decode_identical(round_trip(matrix, tmp_path, "kcd"), SENT)


def test_arxml_round_trip_decodes_identically(matrix, tmp_path):
    """AUTOSAR needs a signal name to be unique in the cluster: with a name shared by two
    layouts (the DBC before issue 28) the way back gave ECU_CMD's STEP HIL_SYNC's 24 bits, and
    a message sent and received by one node (HIL_INJECT before HIL_TESTER) made two ports of
    one name.
    canmatrix's ARXML loader renames frames FRAME_<name> and drops GenMsgCycleTime (meta)."""
    trip = round_trip(matrix, tmp_path, "arxml")
    assert_decode_identical(trip, SENT - {"ECU_DIAG"}, meta=False)
    assert {m.name for m in trip.messages} == {f"FRAME_{m.name}" for m in load_database().messages}


@pytest.mark.xfail(strict=True, reason="canmatrix 1.2's ARXML export writes a simply "
                   "multiplexed frame as a flat I-PDU (no MULTIPLEXED-I-PDU): ECU_DIAG's pages "
                   "come back as overlapping plain signals. Strict: passes once canmatrix "
                   "exports multiplexing - then fold ECU_DIAG into the test above.")
def test_arxml_round_trip_keeps_the_multiplexed_pages(matrix, tmp_path):
    assert_decode_identical(round_trip(matrix, tmp_path, "arxml"), {"ECU_DIAG"}, meta=False)


@pytest.mark.xfail(strict=True, raises=cantools.database.UnsupportedDatabaseFormatError,
                   reason="canmatrix 1.2 writes AUTOSAR 4 SW-BASE-TYPEs without the "
                   "BASE-TYPE-ENCODING cantools 45 requires. Strict: passes once either "
                   "side gives way - then load canmatrix's ARXML in the test above too.")
def test_cantools_reads_the_arxml_canmatrix_writes(matrix, tmp_path):
    formats, db = matrix
    there = tmp_path / "lcacc.arxml"
    formats.dumpp({"": db}, str(there))
    assert_decode_identical(cantools.database.load_file(str(there), strict=False), SENT,
                            meta=False)


def test_json_round_trip_decodes_identically(matrix, tmp_path):
    assert_decode_identical(round_trip(matrix, tmp_path, "json"), SENT - {"ECU_DIAG"})


@pytest.mark.xfail(strict=True, reason="canmatrix's JSON loader (1.2, 1.3.3) assigns "
                   "Signal.multiplex without its setter (mux_val stays None) and skips "
                   "value 0: ECU_DIAG comes back unmultiplexed (its JSON export is "
                   "complete). Strict: passes once canmatrix is fixed - then fold ECU_DIAG "
                   "into the test above.")
def test_json_round_trip_keeps_the_multiplexed_pages(matrix, tmp_path):
    assert_decode_identical(round_trip(matrix, tmp_path, "json"), {"ECU_DIAG"})
