import sys, numpy as np
import os; sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', '..'))
from radiosity_cl.scene import scene as S
from radiosity_cl.scene.bsdf_tables import plastic_exit_albedo
orig = S.BSDF.diffuse_albedo
def fres_cond(c, eta, k):
    n = eta + 1j * k
    s2 = 1 - c * c
    ct = np.sqrt(1 - s2 / (n * n + 0j)) if np.any(n != 0) else None
    c2 = c * c
    eta2, k2 = eta * eta, k * k
    t0 = eta2 - k2 - s2
    a2pb2 = np.sqrt(np.maximum(t0 * t0 + 4 * eta2 * k2, 0))
    a = np.sqrt(np.maximum(0.5 * (a2pb2 + t0), 0))
    t1 = a2pb2 + c2; t2 = 2 * c * a
    rs = (t1 - t2) / (t1 + t2)
    t3 = c2 * a2pb2 + s2 * s2; t4 = t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return np.clip(0.5 * (rs + rp), 0, 1)
def total(self, textures=None):
    base = np.asarray(orig(self, textures), np.float64)
    spec = np.zeros(3)
    sr = np.asarray(self.specular_reflectance, np.float64)
    if self.type in ("plastic", "roughplastic"):
        E = plastic_exit_albedo(self.type, float(self.int_ior) / float(self.ext_ior), max(self.alpha, 1e-4), self.distribution == "ggx")
        spec = (1 - E) * sr
    elif self.type in ("conductor", "roughconductor"):
        mu = (np.arange(512) + 0.5) / 512
        eta, k = np.asarray(self.eta, np.float64), np.asarray(self.k, np.float64)
        F = np.stack([fres_cond(mu, eta[c], k[c]) for c in range(3)], 1)
        spec = (F * 2 * mu[:, None]).mean(0) * sr
    return np.minimum(base + spec, 0.98).astype(np.float32)
S.BSDF.diffuse_albedo = total
from radiosity_cl import cli
sys.exit(cli.main(sys.argv[1:]))
