"""The lowest layer: value types and pure maths that config/, vision/, camera/, mavlink/ and
the simulator all share, importing nothing above them.

* :mod:`.board` - landing boards (:class:`~.board.BoardSpec`): marker ids, positions, sizes.
* :mod:`.camera` - :class:`~.camera.CameraModel`: intrinsics, distortion, projection.
* :mod:`.dictionaries` - marker dictionaries (OpenCV's by name, or a custom file).
* :mod:`.rotation` - rotation matrices and quaternions (body, NED, ENU).
* :mod:`.mount` - how the camera sits on the vehicle.
* :mod:`.link_url` - the MAVLink link's connection strings.

``tests/test_layering.py`` checks that nothing here imports a higher layer.
"""
