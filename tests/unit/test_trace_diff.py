"""Golden traces compared field by field: decisions exactly, floats within the stated tolerance."""

from __future__ import annotations

from hil.trace import FLOAT_ABS_TOL, FLOAT_REL_TOL, first_difference

HEAD = "t_s,v_host_mps,mode,mpc_plan,gap_lo_m,v2v_age_lo_s\n"
ROWS = ["0.0,22.22222222222222,ACC,2,40.0,inf\n", "0.05,22.215888274274143,ACC,1,40.1,0.04\n"]
REF = HEAD + "".join(ROWS)


def test_the_same_trace_and_last_bit_noise_agree() -> None:
    assert first_difference(REF, REF) is None
    noisy = REF.replace("22.215888274274143", "22.215888274274150")  # 7 ulps: another CPU
    assert first_difference(noisy, REF) is None


def test_a_float_beyond_the_tolerance_is_named_with_its_row_and_column() -> None:
    moved = 40.1 * (1 + 10 * FLOAT_REL_TOL) + 10 * FLOAT_ABS_TOL
    diff = first_difference(REF.replace("40.1,", f"{moved!r},"), REF)
    assert diff is not None and (diff.row, diff.t_s, diff.column) == (2, "0.05", "gap_lo_m")
    assert "row 2 (t = 0.05 s), column gap_lo_m" in str(diff) and "want 40.1" in str(diff)


def test_a_decision_is_compared_exactly() -> None:
    diff = first_difference(REF.replace("ACC,1,", "ACC,2,"), REF)
    assert diff is not None and diff.column == "mpc_plan" and (diff.got, diff.want) == ("2", "1")
    # even a change no float tolerance would see
    diff = first_difference(REF.replace("ACC,1,", "ACC,1.0000000000001,"), REF)
    assert diff is not None and diff.column == "mpc_plan"
    assert first_difference(REF.replace("ACC,2", "LCACC,2"), REF).column == "mode"


def test_columns_and_rows_must_match() -> None:
    diff = first_difference(REF.replace(",v2v_age_lo_s", ",v2v_age_s"), REF)
    assert diff is not None and diff.row == 0 and "v2v_age_lo_s" in diff.want
    diff = first_difference(REF + ROWS[1].replace("0.05", "0.1"), REF)
    assert diff is not None and diff.column == "rows" and (diff.got, diff.want) == ("3 rows",
                                                                                  "2 rows")
    assert first_difference(HEAD + ROWS[0], REF).column == "rows"
    assert first_difference(REF.replace(",inf\n", ",nan\n", 1), REF).column == "v2v_age_lo_s"
