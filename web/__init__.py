"""Browser viewer of run directories (viser): replay a finished or running packing run.

``web.scene`` draws (container, placed objects, ghosts, TSDF) with the geometry of
``web.meshes``, ``web.panels`` builds the GUI panels showing the images of ``web.images``,
``web.robot`` poses the arm, ``web.app`` owns the server and ties them to the selected step,
and ``web.view`` is the ``sdfpack view`` subcommand.
"""
