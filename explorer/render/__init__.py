"""Rendering layer of the motion explorer (moderngl; offscreen through EGL on Mesa llvmpipe).

Modules (import what you need; nothing here imports torch or imgui):

* ``camera``        OrbitCamera (Y up, metres) and matrix helpers
* ``context``       create_offscreen_context, OffscreenTarget, gl_renderer_string
* ``skeleton_pose`` BoneLayout, bone_frames, stick_matrices, skinning_matrices (pure numpy)
* ``mannequin``     low-poly unit shapes and the skinned capsule mannequin (pure numpy)
* ``frame``         SceneFrame (what to draw), Look (colours/sizes), SkeletonAssets
* ``scene``         SceneRenderer: shadows, grid ground, sky, instanced crowds
* ``map_view``      MapRenderer: the 2-D latent map scatter into a texture
* ``headless``      render_image, render_frame_png, VideoWriter
* ``synthetic``     a 22-joint humanoid and a procedural walk (tests, benchmark)
* ``bench``         run_render_bench (``python -m explorer.render.bench``)
"""
