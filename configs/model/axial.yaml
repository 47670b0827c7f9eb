name: axial
