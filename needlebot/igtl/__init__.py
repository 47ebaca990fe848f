"""OpenIGTLink in front of the simulated robot: the STATUS message pyigtl lacks (:mod:`.status`),
message framing with its checks (:mod:`.wire`), the BRP robot workphases (:mod:`.phases`), the
robot driven in real time (:mod:`.robot`), the TCP server (:mod:`.server`) and a scripted client
doing what a 3D Slicer user does (:mod:`.session`). See docs/igtl.md.

Nothing heavy is imported here: ``needlebot --help`` stays fast.
"""
