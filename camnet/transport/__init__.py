"""Transports: one interface (base.Transport) for the node's bodies; memory.py is the simulated radio,
the Zenoh transport (a later issue) implements the same interface."""

from camnet.transport.base import Received, Transport, TransportStats

__all__ = ["Received", "Transport", "TransportStats"]
