"""Robot descriptions: read the URDF (document, chain, xacro, packages), its second FK
opinion (torch_fk), and write the calibration back (export, overlay, compensation)."""
