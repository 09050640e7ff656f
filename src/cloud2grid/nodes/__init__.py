"""Live ROS nodes: adapters over the pipelines (the library core never imports ROS)."""
