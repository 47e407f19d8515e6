"""Robot descriptions: read the URDF (document, chain, xacro, packages), its FK cross-check, and write the calibration back (export, overlay, compensation)."""
