"""A 3-D view of the robot as one static HTML page, with no network listener.

meshcat's own ``Visualizer()`` starts a server whose HTTP side listens on all
interfaces. pincal never starts it: :class:`OfflineWindow` stands in for
meshcat's viewer window, records the scene commands that Pinocchio's
``MeshcatVisualizer`` sends into a scene tree, and writes them -- with the
meshcat JavaScript bundle installed with the ``meshcat`` package -- into a
self-contained page, exactly as meshcat's server would for ``static_html()``.
No socket is opened.

The scene is the generated URDF's visual model (legs, joints, base,
platform), placed at an assembled configuration of the closed chain, and
optionally animated through the measurement poses.
"""

from __future__ import annotations

import base64
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import PincalError
from pincal.io.atomic import atomic_write

__all__ = ["OfflineWindow", "robot_scene_html", "write_robot_scene"]


class OfflineWindow:
    """A meshcat 'window' that keeps the scene in memory; nothing is served."""

    web_url = None

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()

    def send(self, command) -> None:  # noqa: ANN001 - a meshcat command
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = command.lower()
        packed = umsgpack.packb(data)
        path = [p for p in data.get("path", "").split("/") if p]
        cmd = data["type"]
        if cmd == "set_transform":
            find_node(self.tree, path).transform = packed
        elif cmd == "set_object":
            node = find_node(self.tree, path)
            node.object = packed
            node.properties = []
        elif cmd == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif cmd == "set_animation":
            find_node(self.tree, path).animation = packed
        elif cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                if path[-1] in parent:
                    del parent[path[-1]]
            else:
                self.tree = SceneTree()

    def get_scene(self) -> str:
        """The self-contained page (meshcat's ``static_html`` layout)."""
        import meshcat
        from meshcat.servers.tree import walk

        blobs = []
        for node in walk(self.tree):
            for data in ([node.object] if node.object is not None else []) + list(node.properties) + \
                    ([node.transform] if node.transform is not None else []) + \
                    ([node.animation] if node.animation is not None else []):
                blobs.append(base64.b64encode(data).decode("ascii"))
        bundle = Path(os.path.dirname(meshcat.__file__)) / "viewer" / "dist" / "main.min.js"
        if not bundle.is_file():
            raise PincalError(f"meshcat's viewer bundle is missing ({bundle}); reinstall meshcat")
        js = bundle.read_text(encoding="utf-8")
        commands = "\n".join(
            f'fetch("data:application/octet-binary;base64,{b}").then(r => r.arrayBuffer())'
            ".then(buf => viewer.handle_command_bytearray(new Uint8Array(buf)));"
            for b in blobs
        )
        return (
            "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>pincal 3-D view</title>"
            "<style>body{margin:0}#meshcat-pane{width:100vw;height:100vh;overflow:hidden}</style>"
            "</head><body><div id=\"meshcat-pane\"></div>\n<script>" + js.replace("</script", "<\\/script")
            + "</script>\n<script>\nvar viewer = new MeshCat.Viewer(document.getElementById("
            "\"meshcat-pane\"));\n" + commands + "\n</script></body></html>\n"
        )

    def get_image(self):  # noqa: ANN201
        raise PincalError("an offline meshcat scene cannot render images; open the HTML page")

    def close(self) -> None:
        pass

    def open(self):  # noqa: ANN201
        return self


def robot_scene_html(geometry, poses: NDArray[np.float64] | None = None,
                     *, fps: int = 2) -> str:  # noqa: ANN001
    """The HTML page of ``geometry``'s URDF at home, animated through ``poses`` (N, 6) if given."""
    import meshcat
    import pinocchio as pin
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    from pincal.mechanisms.hexapod.closed_chain import HexapodClosedChain
    from pincal.mechanisms.hexapod.urdf import render_urdf
    from pincal.rotations import rpy_to_matrix

    chain = HexapodClosedChain(geometry)
    model = chain.chain.model
    xml = render_urdf(geometry)
    visual = pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL)
    collision = pin.GeometryModel()
    vis = meshcat.Visualizer(window=OfflineWindow())
    viz = MeshcatVisualizer(model, collision, visual)
    viz.initViewer(viewer=vis, open=False)
    viz.loadViewerModel(rootNodeName="hexapod")
    q_home = chain.chain.home_configuration()
    viz.display(q_home)
    # Look at the robot from the side and a little above, z up.
    L = float(np.max(np.abs(geometry.b_base[:, :2])))
    h = float(geometry.home_pose[2])
    # meshcat's camera position is given in three.js's y-up frame: (x, z, -y) of ours.
    eye = np.array([1.5 * L, -2.0 * L, 1.25 * h])
    vis["/Cameras/default/rotated/<object>"].set_property("position",
                                                          [eye[0], eye[2], -eye[1]])
    vis["/Cameras/default"].set_transform(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.45 * h],
                                                    [0, 0, 0, 1.0]]))
    if poses is not None and len(poses):
        anim = Animation(default_framerate=fps)
        q = q_home
        for k, pose in enumerate(np.atleast_2d(poses)):
            oM = pin.SE3(rpy_to_matrix(pose[3:]), np.asarray(pose[:3], dtype=float).copy())
            sol = chain.chain.inverse(oM, q)
            if not sol.converged:
                continue
            q = sol.q
            with anim.at_frame(vis, k) as frame:
                viz.viewer = frame
                viz.display(q)
        viz.viewer = vis
        vis.set_animation(anim, play=True, repetitions=0)
    return vis.window.get_scene()


def write_robot_scene(path: str | os.PathLike[str], geometry,  # noqa: ANN001
                      poses: Sequence | None = None) -> Path:
    """Write the scene page atomically."""
    return atomic_write(path, robot_scene_html(geometry, None if poses is None else np.asarray(poses)))
