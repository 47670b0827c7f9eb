name: point_on_line
