"""Evaluation videos: MuJoCo offscreen frames encoded to H.264 MP4 with PyAV.

A :class:`Recorder` renders the simulator's current state (``mujoco.Renderer`` on the
env's own ``MjModel``/``MjData``, so recording reads the state and never steps it) and
streams the frames into the encoder; :meth:`Recorder.finish` closes the file, syncs it
and renames ``PATH.partial`` to ``PATH`` so a killed run never leaves a torn video.

The GL backend is MuJoCo's ``MUJOCO_GL`` (``egl`` or ``osmesa`` without a display); the
Rust side picks it with ``python -m successrl_sim.render --probe`` (exit 0 when a frame
renders, else one line on stderr) before it starts a recording child.

Shadows and reflections are off: on a CPU software renderer (Mesa's llvmpipe) they cost
more than ten times a frame, and the videos are for looking at behaviour.
"""

import os
import sys
from fractions import Fraction


def _renderer(model, width, height):
    import mujoco

    # The offscreen buffer bounds the frame size (MuJoCo's default is 640x480).
    vis = model.vis.global_
    vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
    return mujoco.Renderer(model, height=height, width=width)


def _fast(scene):
    import mujoco

    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


def free_camera(model, config=None):
    """MuJoCo's default free camera, with the attributes of gymnasium's
    ``default_camera_config`` (distance, elevation, trackbodyid, ...) where given."""
    import mujoco
    import numpy as np

    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    for key, value in (config or {}).items():
        if isinstance(value, np.ndarray):
            getattr(cam, key)[:] = value
        else:
            setattr(cam, key, value)
    if cam.trackbodyid >= 0:
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    return cam


class Recorder:
    """Records episodes of one simulator: ``start(path)`` after a reset, ``frame()``
    after the reset and after every agent step, ``finish()`` at the episode's end.

    ``camera`` is a camera id or name of the model, or a ``mujoco.MjvCamera``;
    ``step_seconds`` is the simulated time of one agent step (the video's frame period).
    """

    def __init__(self, model, data, camera, width, height, step_seconds):
        self.model, self.data, self.camera = model, data, camera
        self.width, self.height = width, height
        self.rate = Fraction(1.0 / step_seconds).limit_denominator(1000)
        self.renderer = _renderer(model, width, height)
        self.container = None
        self.frames = 0
        # Render once now: a broken GL setup fails at the child's start, not mid-run.
        self.render()

    def render(self):
        self.renderer.update_scene(self.data, camera=self.camera)
        _fast(self.renderer.scene)
        return self.renderer.render()

    def start(self, path):
        import av

        self.discard()
        self.path, self.tmp = path, f"{path}.partial"
        self.container = av.open(self.tmp, "w", format="mp4")
        stream = self.container.add_stream("libx264", rate=self.rate)
        stream.width, stream.height, stream.pix_fmt = self.width, self.height, "yuv420p"
        self.stream = stream
        self.frames = 0

    @property
    def active(self):
        return self.container is not None

    def frame(self):
        import av

        image = av.VideoFrame.from_ndarray(self.render(), format="rgb24")
        self.container.mux(self.stream.encode(image))
        self.frames += 1

    def finish(self):
        """Flushes the encoder and moves the finished file into place (synced first)."""
        self.container.mux(self.stream.encode(None))
        self.container.close()
        self.container = None
        with open(self.tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(self.tmp, self.path)
        folder = os.open(os.path.dirname(os.path.abspath(self.path)), os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)

    def discard(self):
        """Drops an unfinished recording (an episode cut short by a reset or a quit)."""
        if self.container is None:
            return
        try:
            self.container.close()
        except Exception:
            pass
        self.container = None
        try:
            os.remove(self.tmp)
        except FileNotFoundError:
            pass

    def close(self):
        self.discard()
        self.renderer.close()


def probe():
    """Renders one frame of a one-sphere model with the current ``MUJOCO_GL``."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><light pos='0 0 3'/><geom type='sphere' size='0.2'/>"
        "</worldbody></mujoco>"
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = _renderer(model, 16, 16)
    renderer.update_scene(data)
    pixels = renderer.render()
    renderer.close()
    if pixels.shape != (16, 16, 3):
        raise RuntimeError(f"rendered a frame of shape {pixels.shape}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--probe"]:
        sys.exit("usage: python -m successrl_sim.render --probe")
    try:
        probe()
    except BaseException as e:  # noqa: BLE001 - any failure means no usable backend
        message = " ".join(f"{type(e).__name__}: {e}".split())
        print(message[:300], file=sys.stderr, flush=True)
        os._exit(1)
    os._exit(0)  # skips the GL context's atexit teardown noise
