"""Bundled scenario files and level tables, installed with the package as ``vio_gym.scenarios``.

``load_scenario("smoke")`` finds ``smoke.yaml`` here when no such file exists, and a
scenario that says ``levels: paper`` reads ``levels/paper.yaml`` here, from any folder.
"""
