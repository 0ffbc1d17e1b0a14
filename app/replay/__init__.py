"""Identification of the plant from recorded flights and counterfactual replay of a flight.

``app.replay.identified``: logs to fitted plant parameters and ``plant.toml``; ``app.replay.closed_loop``:
re-fly a recorded flight on the simulator (``replay_flight``); ``app.replay.open_loop``: the control law on the
recorded measurements, tick by tick.
"""
