"""The render pass: camera samples -> method kernel -> film -> EXR/PNG.

Why this layout: every method shares the camera (perspective / thin lens, shutter time),
emitter sampling, materials and the film; they differ only in how indirect diffuse light
enters (one record per method in ``methods.py``; the stages in kernels/render.cl):

- ``direct``     emitted + shadow-ray direct light + specular/glossy chains (no indirect diffuse)
- ``two-pass``   direct + rho/pi * H_indirect interpolated from the radiosity mesh (Wallace, Cohen,
                 Greenberg 1987; Chen, Rushmeier, Miller, Turner 1991)
- ``rushmeier``  direct + one cos*BRDF secondary ray returning (B - E)/pi where it lands (Rushmeier 1988)
- ``reichert``   direct + rho/pi * the per-point gather over all elements (gather.py; Reichert 1992)
                 + a secondary ray for light by way of non-diffuse surfaces
- ``irradiance-cache``  direct + a final gather (many cosine rays reading (B - E)/pi where they
                 land) at sparse cache records, interpolated with their gradients (irrcache.py;
                 Ward, Rubinstein, Clear 1988; Ward, Heckbert 1992)
- ``path``       unbiased path tracer (NEE + MIS + Russian roulette), the reference (checked
                 against Mitsuba 3 in tests/render/test_path_mitsuba.py)
- ``normals``    debug view of shading normals

Modules: ``api.render`` (the driver), ``buffers`` (scene/camera/material packing and struct
mirrors), ``film`` (filters, EXR/PNG), ``cli`` / ``profile_cli`` (subcommands), ``probe``
(test access to the device warps and BSDFs), ``gather`` (Reichert's kernel host side),
``irrcache`` (the irradiance cache's placement and grid).
"""
