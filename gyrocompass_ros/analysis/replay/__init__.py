"""Replaying a recorded bag through the estimators: reading its streams, fitting each method's
schedule to the recorded turn, the report and plots of ``analyze`` (a platform bag), and a
strapdown IMU bag (``strapdown_analyze``)."""
