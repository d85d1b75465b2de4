"""The panel's one page: Bokeh plots on one streaming data source, the bus table, the DTCs and
the controls, with BokehJS inline (the page needs nothing else from the server or the net).

The page opens a websocket to the path it was served from (``.../ws``): the server pushes
samples (each numbered: the page asks from its last number, so a reconnect loses nothing the
server still holds), the bus table and the DTCs; the controls send JSON commands back.
"""

from __future__ import annotations

import html
import json
from importlib.resources import files

from bokeh.embed import components
from bokeh.layouts import column
from bokeh.models import ColumnDataSource, DataRange1d, Range1d
from bokeh.models.annotations import Title
from bokeh.plotting import figure
from bokeh.resources import INLINE

from hil.scenario.faults import PLANT_SENT
from hil.third_node.injector import FAULT_KIND_NAMES
from hil.third_node.panel.model import COLUMNS, MODE_NAMES
from lcacc_ecu.can.contract import ECU_TRANSMITTED

WINDOW_S = 60.0  # the plots follow the last minute
ROLLOVER = 12_000  # points kept in the page: the model's ring


def _figure(title: str, y_label: str, x_range=None, height: int = 170):
    p = figure(title=title, height=height, sizing_mode="stretch_width",
               x_range=x_range or DataRange1d(follow="end", follow_interval=WINDOW_S,
                                              range_padding=0),
               tools="xpan,xwheel_zoom,reset", toolbar_location="right")  # type: ignore[call-arg]
    p.yaxis.axis_label = y_label
    if isinstance(p.title, Title):
        p.title.text_font_size = "11pt"
    return p


def layout():
    """The plots: speeds, front and rear gaps with their required distances, acceleration,
    pedals, mode/warning/takeover, weights, V2V."""
    src = ColumnDataSource({c: [] for c in COLUMNS}, name="samples")
    speed = _figure("Speeds", "km/h")
    x = speed.x_range
    for col, color, label in (("v_host_kmh", "black", "H"), ("v_lo_kmh", "#1f77b4", "Lo"),
                              ("v_ld_kmh", "#2ca02c", "Ld"), ("set_speed_kmh", "grey", "set")):
        speed.line("t_s", col, source=src, color=color, legend_label=label,
                   line_dash="dashed" if col == "set_speed_kmh" else "solid")
    front = _figure("Gaps ahead against eq. 11 (dotted) and d_des (dashed)", "m", x)
    rear = _figure("Gaps behind against eq. 11 (dotted)", "m", x)
    for fig, roles in ((front, (("lo", "#1f77b4"), ("ld", "#2ca02c"))),
                       (rear, (("ro", "#9467bd"), ("rd", "#8c564b")))):
        for role, color in roles:
            fig.line("t_s", f"gap_{role}_m", source=src, color=color, legend_label=role.title())
            fig.line("t_s", f"safe_{role}_m", source=src, color=color, line_dash="dotted")
    front.line("t_s", "d_des_m", source=src, color="#1f77b4", line_dash="dashed",
               legend_label="d_des")
    accel = _figure("Acceleration: command vs measured", "m/s²", x)
    accel.line("t_s", "a_des_mps2", source=src, color="#d62728", legend_label="a_des")
    accel.line("t_s", "a_host_mps2", source=src, color="black", legend_label="a")
    pedals = _figure("Throttle (deg) and brake pressure (MPa)", "deg / MPa", x, height=140)
    pedals.line("t_s", "throttle_deg", source=src, color="#2ca02c", legend_label="throttle")
    pedals.line("t_s", "brake_mpa", source=src, color="#d62728", legend_label="brake",
                line_width=1.5)
    modes = _figure("Mode (0 OFF 1 CC 2 ACC 3 LCACC 4 FAULT), warning, takeover", "", x,
                    height=140)
    modes.y_range = Range1d(-0.2, 4.4)
    modes.step("t_s", "mode", source=src, mode="after", color="#08519c", legend_label="mode")
    modes.step("t_s", "warning", source=src, mode="after", color="#fd8d3c",
               legend_label="warning")
    modes.step("t_s", "takeover", source=src, mode="after", color="#e6550d",
               legend_label="takeover", line_dash="dashed")
    weights = _figure("Weights and lambdas", "", x, height=140)
    for col, color in (("w_lo", "#1f77b4"), ("w_ld", "#2ca02c"), ("w_cc", "grey"),
                       ("lambda_lo", "#17becf"), ("lambda_ld", "#bcbd22")):
        weights.line("t_s", col, source=src, color=color, legend_label=col)
    v2v = _figure("V2V: Lo message age (s), loss (%)", "", x, height=120)
    v2v.line("t_s", "v2v_age_lo_s", source=src, color="#1f77b4", legend_label="age Lo")
    v2v.line("t_s", "v2v_loss_pct", source=src, color="#d62728", legend_label="loss %")
    for fig in (speed, front, rear, accel, pedals, modes, weights, v2v):
        fig.legend.location = "top_left"
        fig.legend.label_text_font_size = "8pt"
        fig.legend.orientation = "horizontal"
        fig.legend.background_fill_alpha = 0.6
    return column(speed, front, rear, accel, pedals, modes, weights, v2v,
                  sizing_mode="stretch_width")


def _options(values) -> str:
    return "".join(f'<option value="{html.escape(v)}">{html.escape(v)}</option>' for v in values)


def render(title: str) -> str:
    """The page (the websocket's path is relative to it: no secret is written into it twice)."""
    script, div = components(layout())
    config = {"columns": list(COLUMNS), "modes": list(MODE_NAMES), "rollover": ROLLOVER}
    messages = sorted(set(PLANT_SENT) | set(ECU_TRANSMITTED))
    return PAGE.format(
        title=html.escape(title), resources=INLINE.render(), script=script, div=div,
        config=json.dumps(config), kinds=_options(FAULT_KIND_NAMES), messages=_options(messages),
        client=(files("hil.third_node.panel") / "panel.js").read_text())


PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
{resources}
<style>
body {{ font: 14px/1.4 system-ui, sans-serif; margin: 0; color: #222; }}
header {{ position: sticky; top: 0; z-index: 5; background: #fff; border-bottom: 1px solid #ccc;
         padding: 0.4em 1em; }}
main {{ display: grid; grid-template-columns: minmax(0, 3fr) minmax(300px, 1fr); gap: 1em;
       padding: 0.5em 1em; }}
fieldset {{ border: 1px solid #ccc; margin: 0 0 0.6em; }} legend {{ font-weight: 600; }}
button {{ margin: 0.15em; }} .bad {{ color: #b42318; font-weight: 600; }}
table {{ border-collapse: collapse; font-size: 12px; width: 100%; }}
td, th {{ border-bottom: 1px solid #eee; padding: 1px 4px; text-align: right; }}
td:nth-child(2), th:nth-child(2) {{ text-align: left; }} tr.off td {{ color: #b42318; }}
#now {{ font-weight: 600; margin-left: 1em; }} input {{ width: 5em; }}
#dtc {{ max-height: 12em; overflow-y: auto; margin: 0; padding-left: 1.2em; }}
</style></head><body>
<header><b>{title}</b> <span id="status">connecting...</span> <span id="now"></span>
<span style="float:right">mode <b id="mode">-</b> | samples <b id="samples">0</b>
(last #<span id="seq">-</span>)</span></header>
<main><section>{div}</section>
<aside>
<fieldset><legend>Driver</legend>
<div>Turn signal
<button id="turn-left" data-what="turn-signal" data-value="left">left</button>
<button id="turn-off" data-what="turn-signal" data-value="off">off</button>
<button id="turn-right" data-what="turn-signal" data-value="right">right</button></div>
<div>ACC <button id="acc-on" data-what="acc" data-value="on">on</button>
<button id="acc-off" data-what="acc" data-value="off">off</button></div>
<div>Pedals <button id="brake" data-what="pedal" data-value="brake">brake</button>
<button id="gas" data-what="pedal" data-value="gas">gas</button>
<button id="release" data-what="pedal" data-value="release">release</button></div>
<div>Set speed <input id="set-speed" value="100"> km/h
<button id="set-speed-go" data-what="set-speed" data-input="set-speed">set</button></div>
<div>Time gap <input id="time-gap" value="1.8"> s
<button id="time-gap-go" data-what="time-gap" data-input="time-gap">set</button></div>
</fieldset>
<fieldset><legend>Fault injection</legend>
<select id="fault-kind">{kinds}</select> <select id="fault-message">{messages}</select>
for <input id="fault-duration" value="2"> s <button id="fault-go">inject</button>
</fieldset>
<p id="reply"></p>
<fieldset><legend>DTCs (UDS 0x19)</legend><ul id="dtc"><li>-</li></ul></fieldset>
<fieldset><legend>Bus</legend>
<table><thead><tr><th>ID</th><th>message</th><th>Hz</th><th>DBC</th><th>age ms</th>
<th>crc</th><th>cnt</th><th>frames</th></tr></thead><tbody id="bus"></tbody></table>
</fieldset>
</aside></main>
<script type="application/json" id="cfg">{config}</script>
{script}
<script>{client}</script>
</body></html>
"""
