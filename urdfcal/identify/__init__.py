"""Identification: registration, model choice, closed form, least squares, contact,
compliance, and the pipeline that runs them (:mod:`urdfcal.identify.calibrate`)."""
