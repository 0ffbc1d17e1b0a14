"""The ground station assembled: the station wired to the dashboard (``serve``) and to a headless live flight
(``fly --mocap zenoh``), with the lab's plugs (ROS 2, Foxglove) and the batch's suggestions."""
