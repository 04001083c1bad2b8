"""Transports behind one small interface (comms.bus.Bus): in-process now, Zenoh later."""
