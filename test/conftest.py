"""Shared test set-up: each test process gets its own ROS domain so parallel runs do not talk."""
import os

os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 200))
