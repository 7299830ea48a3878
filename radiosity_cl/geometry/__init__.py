"""Geometry: the BVH (host build, ``bvh.py``) and device ray casting (``raycast.py``).

Why a package: the element mesh of the radiosity pass lives here too (``elements.py``); importing
this package stays cheap (no OpenCL, no BVH build) until a submodule is used.
"""
