"""Opening python-can buses from the configuration, with kernel-side receive filters.

On socketcan the filters are installed on the socket (``CAN_RAW_FILTER``), so frames with other IDs never
reach the process: on a loaded vehicle bus (2000+ frames/s, most of them of no interest) this is what keeps
the decoder's share of a core small. Reconnecting after the interface goes away is
:mod:`estimatord.io.reconnect`'s job; it calls :func:`open_bus` again.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import can

from estimatord.config import BusConfig


def open_bus(
    bus: BusConfig,
    can_filters: Sequence[dict[str, Any]] | None = None,
    channel: str | None = None,
    interface: str | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """A python-can bus for ``bus`` (``channel``/``interface`` override the configuration, e.g. ``vcan0``).

    The bitrate is passed to interfaces that set it themselves; on socketcan it is a property of the link,
    set with ``ip link`` (or systemd-networkd) before estimatord starts, and python-can ignores it.
    """
    iface = interface or bus.interface
    args: dict[str, Any] = {
        "interface": iface,
        "channel": channel or bus.channel,
        "can_filters": list(can_filters) if can_filters is not None else None,
        "fd": bus.fd,
    }
    if iface != "socketcan":
        args["bitrate"] = bus.bitrate
        if bus.fd and bus.data_bitrate:
            args["data_bitrate"] = bus.data_bitrate
    args.update(kwargs)
    return can.Bus(**args)
