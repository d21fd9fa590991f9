"""Object space: meshes, their curvature, multi-scale smoothed normals and the built-in scene.

Everything here works on vertices and faces (numpy, or torch for per-frame work);
the image-space core (``relief``, ``arm``, ``styles``) never imports it.
"""
