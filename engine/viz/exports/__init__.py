"""The writers behind engine.viz.export: what is computed per frame (quantities), VTK
XML PolyData series (.vtp + .pvd, vtk_xml), VTKHDF series (one file per series and
role, vtkhdf) and LAMMPS text dumps (lammps)."""
