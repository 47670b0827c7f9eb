name: planar
