"""Landing-pad tools: printing boards and calibration targets, camera calibration, the marker
study and the nested pad designer. Nothing here runs in flight; it prepares what flies."""
