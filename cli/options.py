"""Option parsers shared by several commands."""

from __future__ import annotations

import click

from laserline.geometry.scan import SENSOR_PRESETS, SensorModel


class SizeType(click.ParamType):
    name = "WxH"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            w, h = (int(x) for x in str(value).lower().split("x"))
        except ValueError:
            self.fail(f"{value!r} is not WIDTHxHEIGHT (e.g. 320x256)", param, ctx)
        if w < 8 or h < 8:
            self.fail(f"{value!r} is too small", param, ctx)
        return (w, h)


def sensor_from_option(value: str) -> SensorModel:
    """A preset name, or key=value pairs over the paper preset (fov_deg=270,resolution_deg=0.5,...)."""
    if value in SENSOR_PRESETS:
        return SENSOR_PRESETS[value]
    fields = dict(SENSOR_PRESETS["paper"].__dict__)
    fields["name"] = "custom"
    for part in value.split(","):
        if "=" not in part:
            raise click.BadParameter(f"{value!r}: a preset ({', '.join(SENSOR_PRESETS)}) or key=value,... pairs")
        k, v = part.split("=", 1)
        if k not in fields or k == "name":
            raise click.BadParameter(f"unknown sensor field {k!r}; fields: {', '.join(f for f in fields if f != 'name')}")
        fields[k] = float(v)
    try:
        return SensorModel(**fields)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc


def parse_number_list(text: str, param_hint: str) -> list[int]:
    """"1,5-9, 12" -> [1, 5, 6, 7, 8, 9, 12]; a bad part is a click error naming the option."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-"))
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise click.BadParameter(f"{part!r} is not a number or a range a-b", param_hint=param_hint) from None
    return out


def parse_heights(text: str, param_hint: str = "--heights") -> list[float]:
    """"0.1:2.1:0.2" (start:stop:step metres, stop included) or "0.4,0.8,1.2" -> heights in metres."""
    import numpy as np

    try:
        if ":" in text:
            a, b, c = (float(x) for x in text.split(":"))
            if c <= 0 or b < a:
                raise ValueError
            hs = [round(float(h), 6) for h in np.arange(a, b + c / 2, c)]
        else:
            hs = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise click.BadParameter(f"{text!r} is not start:stop:step or a list h1,h2,... (metres)", param_hint=param_hint) from None
    if not hs or any(h <= 0 for h in hs):
        raise click.BadParameter(f"{text!r}: heights must be positive", param_hint=param_hint)
    return hs
