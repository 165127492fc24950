"""Timing traces: record a run, export it (Perfetto, Chrome JSON, VCD), analyse and report it.

    from emu.trace import Recorder, analyze, export_perfetto, text_report
    rec = Recorder("run.bbtrace")              # or Recorder() to keep it in memory
    Kernel(seed=0, monitors=[rec]).run(app_main, until_ms=100)
    trace = rec.close()                        # or emu.trace.load("run.bbtrace")
    export_perfetto(trace, "run.pftrace")      # open in https://ui.perfetto.dev
    print(text_report(analyze(trace)))

Exporters and plots import their third-party packages (perfetto, pyvcd, matplotlib) only
when called.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from emu.trace.format import TraceError

if TYPE_CHECKING:
    from emu.trace.analysis import Analysis, analyze
    from emu.trace.reader import Trace, load
    from emu.trace.recorder import Recorder, record

#: name -> the module of this package that defines it, imported on first use: the kernel
#: imports this package (for its inline recorder's record codes) without paying for the rest
_LAZY: dict[str, str] = {"Analysis": "analysis", "analyze": "analysis", "Trace": "reader",
                         "load": "reader", "Recorder": "recorder", "record": "recorder"}


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'emu.trace' has no attribute {name!r}")
    value = globals()[name] = getattr(importlib.import_module(f"emu.trace.{mod}"), name)
    return value


def export_perfetto(trace: Trace, path: str, **kw: Any) -> str:
    """Write a Perfetto protobuf trace (see :mod:`emu.trace.perfetto_export`)."""
    from emu.trace.perfetto_export import export_perfetto as f
    return f(trace, path, **kw)


def export_chrome_json(trace: Trace, path: str, **kw: Any) -> str:
    """Write Chrome trace-event JSON (see :mod:`emu.trace.chrome_json`)."""
    from emu.trace.chrome_json import export_chrome_json as f
    return f(trace, path, **kw)


def export_vcd(trace: Trace, path: str) -> str:
    """Write a VCD file (see :mod:`emu.trace.vcd_export`)."""
    from emu.trace.vcd_export import export_vcd as f
    return f(trace, path)


#: file extension -> export (``export_by_extension``)
EXTENSIONS: dict[str, str] = {".pftrace": "perfetto", ".perfetto-trace": "perfetto",
                              ".pb": "perfetto", ".json": "json", ".vcd": "vcd",
                              ".bbtrace": "bbtrace"}


def export_by_extension(source: Recorder | Trace, path: str) -> str:
    """Write ``source`` (a Recorder, closed here, or a Trace) in the format ``path``'s
    extension names (see :data:`EXTENSIONS`); returns the path."""
    from emu.trace.recorder import Recorder
    trace = source.close() if isinstance(source, Recorder) else source
    low = path.lower()
    fmt = next((f for ext, f in EXTENSIONS.items() if low.endswith(ext)), None)
    if fmt is None:
        raise ValueError(f"cannot tell the trace format from {path!r}: use one of "
                         f"{', '.join(EXTENSIONS)}")
    if fmt == "perfetto":
        return export_perfetto(trace, path)
    if fmt == "json":
        return export_chrome_json(trace, path)
    if fmt == "vcd":
        return export_vcd(trace, path)
    return trace.save(path)


def text_report(analysis: Analysis) -> str:
    """The timing report as text (see :mod:`emu.trace.report`)."""
    from emu.trace.report import text_report as f
    return f(analysis)


__all__ = ["EXTENSIONS", "Analysis", "Recorder", "Trace", "TraceError", "analyze",
           "export_by_extension", "export_chrome_json", "export_perfetto", "export_vcd", "load",
           "record", "text_report"]
