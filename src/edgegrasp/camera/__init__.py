"""The camera: boards, Zhang calibration, undistortion, and the calibration stage over image folders."""
