"""The overhead camera's vision: the blob pipeline (``pipeline``), calibration, frame sources (Kinect, OpenCV
device, recordings, simulation) and a Drake LeafSystem around the pipeline (``system``). ``pipeline``,
``calibration`` and ``sources`` import no Drake, so they run on the lab PC."""
