"""`lcacc monitor`'s table: a row per multiplexed page, rate vs DBC cycle time, E2E errors."""

from __future__ import annotations

import can

from hil.third_node.monitor import BusStatistics, render
from lcacc_ecu.can.contract import Contract, EcuDiagnostics
from lcacc_ecu.core.types import HostState


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def rows_of(table: str) -> dict[str, str]:
    return {line.split()[1]: line for line in table.splitlines()[2:]}


def test_pages_rates_and_e2e_errors():
    clock = FakeClock()
    stats = BusStatistics(now=clock)
    contract = Contract()
    host = HostState(speed_mps=20.0, accel_mps2=0.0, gear=4)
    for step in range(20):  # one second of wall time, no sync: wall time base
        clock.t += 0.05
        stats.on_message_received(contract.encode_host(host))  # 20 Hz as the DBC says
        # ECU_CMD twice per cycle (40 Hz instead of 20), the same frame: counter repeated
        for frame in contract.encode_outputs(_outputs(), step)[-1:] * 2:
            stats.on_message_received(frame)
        if step % 2 == 0:  # ECU_DIAG every 100 ms: four pages back to back
            for frame in contract.encode_diag(EcuDiagnostics()):
                stats.on_message_received(frame)
    bad = contract.encode_host(host)
    bad.data = bytearray([bad.data[0] ^ 0xFF, *bad.data[1:]])  # broken CRC
    stats.on_message_received(bad)
    stats.roll()
    table = render(stats, clock.t + 0.2)
    assert table.splitlines()[0].startswith("rates per wall second")
    rows = rows_of(table)
    assert {f"ECU_DIAG[{p}]" for p in range(4)} <= rows.keys()
    assert "ECU_DIAG" not in rows
    host_row = rows["HOST_STATE"].split()
    assert host_row[2:4] == ["21.0", "20.0"]  # within 20 % of the DBC: no flag
    assert host_row[4:7] == ["200", "1", "0"]  # age, 1 CRC error, no counter error
    cmd = rows["ECU_CMD"].split()
    assert cmd[2:5] == ["40.0", "20.0", "!"]  # twice the DBC rate: flagged
    assert int(cmd[7]) >= 19  # every second copy repeats the alive counter
    diag = rows["ECU_DIAG[1]"].split()
    assert diag[2:4] == ["10.0", "10.0"] and "REJ_CRC=" in rows["ECU_DIAG[1]"]


def test_rates_follow_simulated_time_while_syncs_arrive():
    clock = FakeClock()
    stats = BusStatistics(now=clock)
    contract = Contract()
    stats.on_message_received(contract.encode_sync(0, 0.0))
    for step in range(1, 41):  # 2 s of simulated time in 0.2 s of wall time (10x)
        clock.t += 0.005
        stats.on_message_received(contract.encode_host(HostState(20.0, 0.0, 4)))
        stats.on_message_received(contract.encode_sync(step, step * 0.05))
    stats.roll()
    table = render(stats, clock.t)
    assert table.startswith("rates per simulated second")
    assert rows_of(table)["HOST_STATE"].split()[2:5] == ["20.0", "20.0", "0"]
    assert isinstance(stats.rows[(0x110, None)].last, can.Message)


def _outputs():
    from lcacc_ecu.core.types import Mode, Outputs

    return Outputs(throttle_deg=1.0, brake_pressure_pa=0.0, a_des_mps2=0.5, mode=Mode.ACC,
                   lambda_lo=1.0, lambda_ld=0.0, warning=False, warning_mask=0,
                   mss_margin_m=0.0, lane_progress=0.0, solver_ok=True, solver_fallback=False,
                   solver_iterations=1, solver_time_us=1.0, valid=True)
