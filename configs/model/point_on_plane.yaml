name: point_on_plane
