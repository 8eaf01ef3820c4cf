"""Tests of the mocap bridge and the fake QTM server."""
