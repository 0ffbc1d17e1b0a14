"""The station: one supervised loop driver over vehicle ports (simulated plant, zenoh mocap, MAVLink)."""
