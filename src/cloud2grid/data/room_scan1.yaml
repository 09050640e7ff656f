# Parameters for the packaged sample (PCL's room_scan1.pcd, a 3D laser scan of a room).
# The cloud is z-up with the floor at about z = -1.3 m (it spans -1.36 .. -1.22 m).
method: height
resolution: 0.05
margin: 0.25
ground_z: -1.3
min_obstacle_height: 0.15
max_obstacle_height: 2.0
# About 20% of the points are self/mount returns within 0.5 m of the scanner.
min_range: 0.6
# Beyond ~7 m the scan only holds sparse returns through the doorway and windows.
max_range: 7.0
