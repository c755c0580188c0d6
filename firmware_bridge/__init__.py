"""Robot-side MAVLink endpoint exposing a HAL backend the way robot firmware would."""
