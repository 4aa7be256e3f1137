"""Xsens MTi IMUs over the Xbus protocol (MTData2 output)."""
