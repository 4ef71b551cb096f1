"""Protocols: time-dependent box schedules, triggers, and the runs built from them."""
