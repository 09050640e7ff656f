"""Where the cloud is: frame conventions, rigid transforms, camera intrinsics, the floor, sensor presets."""
