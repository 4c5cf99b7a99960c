"""Read piezo-hil run directories into pandas, with the run's units and flags.

    import sys; sys.path.insert(0, "python")   # or install this folder
    import piezo_hil
    df = piezo_hil.read_run("runs/pi-10hz-20261217T091203.123Z")
    df.attrs["units"]["y"]        # "um", or what the run's I/O process declared
    df[df.missed_sample]          # cycles whose sample did not arrive

Columns are those of telemetry.npy (seq, t, r, y, u, e, the four latencies in ns, flags),
one boolean column per flag bit, and the experiment's `[recording] signals` from
signals.npy when it has any (row for row, same seq).
"""
import json
import pathlib

import numpy as np
import pandas as pd

#: The bits of the `flags` column.
FLAGS = {
    "missed_sample": 1 << 0,
    "overrun": 1 << 1,
    "limited": 1 << 2,
    "safe": 1 << 3,
    "retuned": 1 << 4,
}


def units(manifest):
    """Column name -> unit, with position and drive as the run's channels declared them."""
    out = {c["name"]: c["unit"] for c in manifest["columns"]}
    declared = {
        c["role"]: c["unit"]
        for c in manifest.get("summary", {}).get("io_channels", [])
        if c.get("unit")
    }
    for name in ("r", "y", "e"):
        out[name] = declared.get("position", out[name])
    out["u"] = declared.get("drive", out["u"])
    return out


def read_run(run_dir):
    """The run's records as a DataFrame; `attrs` holds `units` and the `manifest`."""
    d = pathlib.Path(run_dir)
    manifest = json.loads((d / "manifest.json").read_text())
    rec = np.load(d / manifest["binary"]["file"])
    df = pd.DataFrame({name: rec[name] for name in rec.dtype.names})
    extra = d / "signals.npy"
    if extra.exists():
        sig = np.load(extra)
        if not np.array_equal(sig["seq"], rec["seq"]):
            raise ValueError(f"{extra}: its rows are not those of telemetry.npy")
        for name in sig.dtype.names[1:]:
            df[name] = sig[name]
    for name, bit in FLAGS.items():
        df[name] = (df["flags"].to_numpy() & bit) != 0
    u = units(manifest)
    declared = {
        c["role"]: c["unit"]
        for c in manifest.get("summary", {}).get("io_channels", [])
        if c.get("unit")
    }
    for name in df.columns:
        if name not in u and name not in FLAGS:
            # A controller's signals carry no declared unit; the velocity its channel's.
            u[name] = declared.get("velocity", "") if name == "velocity" else ""
    df.attrs["units"] = u
    df.attrs["manifest"] = manifest
    return df
