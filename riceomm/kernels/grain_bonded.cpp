// riceomm GrainBondedForce: a grain's bonded terms in one OpenMM force with a threaded C++ kernel.
//
// Exactly the energies and forces of OpenMM's HarmonicBondForce (E = k/2 (r - b)^2),
// HarmonicAngleForce (E = K/2 (theta - theta0)^2, scaled by the global parameter
// "hardness_strength", or another name: a second force of angles alone is another effect's) and
// riceomm's GrainCore CustomBondForce (WCA between 1-3 beads,
// E = 4 eps [(s/r)^12 - (s/r)^6 + 1/4] for r < 2^(1/6) s, scaled by "core_strength"), in double
// precision, without periodic images (grains are whole). One kernel serves the Reference and
// CPU platforms (both keep double positions and forces in ReferencePlatform::PlatformData);
// the terms are split in SLICES fixed slices spread over the platform's threads, each slice with its
// own force buffer, summed in slice order (the result depends on neither thread count nor timing).
//
// Built and loaded by riceomm/kernels/plugin.py; created from Python through XmlSerializer
// (the serialization proxy below), so no SWIG wrapper is needed.

#include "openmm/Force.h"
#include "openmm/Kernel.h"
#include "openmm/KernelFactory.h"
#include "openmm/KernelImpl.h"
#include "openmm/OpenMMException.h"
#include "openmm/Platform.h"
#include "openmm/System.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/ForceImpl.h"
#include "openmm/internal/ThreadPool.h"
#include "openmm/reference/ReferencePlatform.h"
#include "openmm/serialization/SerializationNode.h"
#include "openmm/serialization/SerializationProxy.h"
#include "threads.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <map>
#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif
#include <string>
#include <typeinfo>
#include <utility>
#include <vector>

using namespace OpenMM;

namespace riceomm {

static const char* KERNEL_NAME = "CalcRiceommGrainBondedForce";
static const char* HARDNESS = "hardness_strength";
static const char* CORE = "core_strength";

struct Bond { int i, j; double b, k; };
// E = K/2 d^2 + L d + C, d = theta - theta0 (L, C: a term linear in the angle, PlasticCreep's; 0 else)
struct Angle { int i, j, k; double t0, K, L = 0.0, C = 0.0; };
struct Core { int i, j; double s, e; };

class GrainBondedForce : public Force {
public:
    std::vector<Bond> bonds;
    std::vector<Angle> angles;
    std::vector<Core> cores;
    double hardnessStrength = 1.0, coreStrength = 1.0;
    // Context parameters of the angles' and the cores' live strengths (declared only where the force
    // has such terms): a second force of angles alone, under another name, is another effect's.
    std::string hardnessName = HARDNESS, coreName = CORE;
    // The kernels read the angles from the force at every evaluation, so linear terms set live
    // (riceomm_bonded_force_set_angle_linear) are theirs at the next one; kernels skip them otherwise.
    bool linear = false;
    bool usesPeriodicBoundaryConditions() const override { return false; }
protected:
    ForceImpl* createImpl() const override;
};

class CalcGrainBondedKernel : public KernelImpl {
public:
    CalcGrainBondedKernel(std::string name, const Platform& platform) : KernelImpl(name, platform) {}
    void initialize(const GrainBondedForce& force) {
        bonds = force.bonds;
        owner = &force;  // the angles stay the force's (their linear terms may be set live)
        hardnessName = force.hardnessName;
        coreName = force.coreName;
        cores = force.cores;
        const std::vector<Angle>& angles = owner->angles;
        cos0.resize(angles.size());
        sin0.resize(angles.size());
        for (size_t m = 0; m < angles.size(); m++) {
            cos0[m] = std::cos(angles[m].t0);
            sin0[m] = std::sin(angles[m].t0);
        }
        ranges.assign(SLICES, {0, 0});
        for (int t = 0; t < SLICES; t++) {  // the beads slice t writes
            int lo = INT_MAX, hi = 0;
            auto take = [&](int i) { lo = std::min(lo, i); hi = std::max(hi, i + 1); };
            for (auto [m0, m1] = slice(bonds, t, SLICES); m0 < m1; m0++)
                take(bonds[m0].i), take(bonds[m0].j);
            for (auto [m0, m1] = slice(angles, t, SLICES); m0 < m1; m0++)
                take(angles[m0].i), take(angles[m0].j), take(angles[m0].k);
            for (auto [m0, m1] = slice(cores, t, SLICES); m0 < m1; m0++)
                take(cores[m0].i), take(cores[m0].j);
            if (lo < hi)
                ranges[t] = {lo, hi};
        }
    }
    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) {
        auto* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        const std::vector<Vec3>& x = *data->positions;
        std::vector<Vec3>& f = *data->forces;
        const double hs = owner->angles.empty() ? 0.0 : context.getParameter(hardnessName);
        const double cs = cores.empty() ? 0.0 : context.getParameter(coreName);
        ThreadPool& pool = data->threads;
        const double e = runBuffered(pool, buffers, energies, ranges, f, includeForces,
                                     [&](std::vector<Vec3>& out, int t) { return compute(x, out, t, SLICES, hs, cs); });
        return includeEnergy ? e : 0.0;
    }

private:
    // Cephes' atan for |t| <= 0.66: rational approximation, relative error <= 2.2e-16 (measured
    // against std::atan on 2e6 points).
    static double atanSmall(double t) {
        const double z = t * t;
        const double p = (((-8.750608600031904122785e-1 * z - 1.615753718733365076637e1) * z
                            - 7.500855792314704667340e1) * z - 1.228866684490136173410e2) * z
                         - 6.485021904942025371773e1;
        const double q = ((((z + 2.485846490142306297962e1) * z + 1.650270098316988542046e2) * z
                           + 4.328810604912902668951e2) * z + 4.853903996359136964868e2) * z
                         + 1.945506571482613964425e2;
        return t + t * z * p / q;
    }
    // theta - theta0 of angle m from rn = |a x c| = |a||c| sin(theta) and dot = a.c = |a||c| cos(theta):
    // the addition theorem gives |a||c| (sin d, cos d); for |tan d| <= 0.66 (all but strongly bent
    // angles) d = atanSmall(sin d / cos d), else std::atan2. 30 % cheaper per angle than atan2 alone.
    double deviation(double rn, double dot, size_t m) const {
        const double sd = rn * cos0[m] - dot * sin0[m], cd = dot * cos0[m] + rn * sin0[m];
        if (cd > 0.0 && std::fabs(sd) <= 0.66 * cd)
            return atanSmall(sd / cd);
        return std::atan2(rn, dot) - owner->angles[m].t0;
    }
    // One angle, scalar: E = K/2 d^2 + L d + C, d = theta - theta0 (all scaled by hs).
    double angleOne(const std::vector<Vec3>& x, std::vector<Vec3>& out, size_t m, double hs) const {
        const Angle& q = owner->angles[m];
        const Vec3 a = x[q.i] - x[q.j], c = x[q.k] - x[q.j];
        const Vec3 nrm = a.cross(c);
        const double rn = std::sqrt(nrm.dot(nrm));
        const double kk = hs * q.K, d = deviation(rn, a.dot(c), m);
        const double e = 0.5 * kk * d * d + hs * (q.L * d + q.C);
        if (rn < 1e-12)  // collinear: no defined bending direction
            return e;
        // dE/dd = hs (K d + L) (= hs K d exactly where L = 0);
        // d theta / d x_i = (a x n) / (|a|^2 |n|),  d theta / d x_k = -(c x n) / (|c|^2 |n|)
        const double g = kk * d + hs * q.L;
        const Vec3 fi = a.cross(nrm) * (-g / (a.dot(a) * rn));
        const Vec3 fk = c.cross(nrm) * (g / (c.dot(c) * rn));
        out[q.i] += fi;
        out[q.k] += fk;
        out[q.j] -= fi + fk;
        return e;
    }

    // Angles a0..a1. With AVX2 + FMA four angles at a time: the same formulas lane by lane, forces
    // added to the beads in the scalar order; a block with a strongly bent (|tan d| > 0.66) or
    // collinear angle is done by angleOne.
    double angleRange(const std::vector<Vec3>& x, std::vector<Vec3>& out, size_t a0, size_t a1, double hs) const {
        double e = 0.0;
        size_t m = a0;
#if defined(__AVX2__) && defined(__FMA__)
        const double* X = reinterpret_cast<const double*>(x.data());
        double* O = reinterpret_cast<double*>(out.data());
        const __m256d zero = _mm256_setzero_pd(), hsv = _mm256_set1_pd(hs), lim = _mm256_set1_pd(0.66);
        const __m256d tiny = _mm256_set1_pd(1e-12), half = _mm256_set1_pd(0.5);
        const __m256d absMask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
        const bool linear = owner->linear;  // the base model's angles have none
        __m256d ev = zero;
        for (; m + 4 <= a1; m += 4) {
            const Angle* q = &owner->angles[m];
            auto get = [&](int c, int which) {  // coordinate c of bead i (0), j (1) or k (2) of the 4 angles
                auto idx = [&](const Angle& g) { return which == 0 ? g.i : (which == 1 ? g.j : g.k); };
                return _mm256_set_pd(X[3 * idx(q[3]) + c], X[3 * idx(q[2]) + c], X[3 * idx(q[1]) + c], X[3 * idx(q[0]) + c]);
            };
            const __m256d jx = get(0, 1), jy = get(1, 1), jz = get(2, 1);
            const __m256d ax = _mm256_sub_pd(get(0, 0), jx), ay = _mm256_sub_pd(get(1, 0), jy), az = _mm256_sub_pd(get(2, 0), jz);
            const __m256d cx = _mm256_sub_pd(get(0, 2), jx), cy = _mm256_sub_pd(get(1, 2), jy), cz = _mm256_sub_pd(get(2, 2), jz);
            const __m256d nx = _mm256_fmsub_pd(ay, cz, _mm256_mul_pd(az, cy));
            const __m256d ny = _mm256_fmsub_pd(az, cx, _mm256_mul_pd(ax, cz));
            const __m256d nz = _mm256_fmsub_pd(ax, cy, _mm256_mul_pd(ay, cx));
            const __m256d rn = _mm256_sqrt_pd(_mm256_fmadd_pd(nx, nx, _mm256_fmadd_pd(ny, ny, _mm256_mul_pd(nz, nz))));
            const __m256d dot = _mm256_fmadd_pd(ax, cx, _mm256_fmadd_pd(ay, cy, _mm256_mul_pd(az, cz)));
            const __m256d c0 = _mm256_loadu_pd(&cos0[m]), s0 = _mm256_loadu_pd(&sin0[m]);
            const __m256d sd = _mm256_fmsub_pd(rn, c0, _mm256_mul_pd(dot, s0));
            const __m256d cd = _mm256_fmadd_pd(dot, c0, _mm256_mul_pd(rn, s0));
            const __m256d ok = _mm256_and_pd(_mm256_and_pd(_mm256_cmp_pd(cd, zero, _CMP_GT_OQ),
                                                           _mm256_cmp_pd(_mm256_and_pd(sd, absMask), _mm256_mul_pd(lim, cd), _CMP_LE_OQ)),
                                             _mm256_cmp_pd(rn, tiny, _CMP_GE_OQ));
            if (_mm256_movemask_pd(ok) != 0xF) {
                for (int l = 0; l < 4; l++)
                    e += angleOne(x, out, m + l, hs);
                continue;
            }
            const __m256d d = atanSmall4(_mm256_div_pd(sd, cd));
            const __m256d kk = _mm256_mul_pd(hsv, _mm256_set_pd(q[3].K, q[2].K, q[1].K, q[0].K));
            const __m256d kd0 = _mm256_mul_pd(kk, d);
            ev = _mm256_fmadd_pd(_mm256_mul_pd(half, kd0), d, ev);
            __m256d kd = kd0;
            if (linear) {  // + hs (L d + C); dE/dd + hs L
                const __m256d L = _mm256_mul_pd(hsv, _mm256_set_pd(q[3].L, q[2].L, q[1].L, q[0].L));
                const __m256d C = _mm256_mul_pd(hsv, _mm256_set_pd(q[3].C, q[2].C, q[1].C, q[0].C));
                ev = _mm256_add_pd(ev, _mm256_fmadd_pd(L, d, C));
                kd = _mm256_add_pd(kd0, L);
            }
            const __m256d aa = _mm256_fmadd_pd(ax, ax, _mm256_fmadd_pd(ay, ay, _mm256_mul_pd(az, az)));
            const __m256d cc = _mm256_fmadd_pd(cx, cx, _mm256_fmadd_pd(cy, cy, _mm256_mul_pd(cz, cz)));
            const __m256d gi = _mm256_div_pd(_mm256_sub_pd(zero, kd), _mm256_mul_pd(aa, rn));
            const __m256d gk = _mm256_div_pd(kd, _mm256_mul_pd(cc, rn));
            alignas(32) double fi[3][4], fk[3][4];
            _mm256_store_pd(fi[0], _mm256_mul_pd(_mm256_fmsub_pd(ay, nz, _mm256_mul_pd(az, ny)), gi));
            _mm256_store_pd(fi[1], _mm256_mul_pd(_mm256_fmsub_pd(az, nx, _mm256_mul_pd(ax, nz)), gi));
            _mm256_store_pd(fi[2], _mm256_mul_pd(_mm256_fmsub_pd(ax, ny, _mm256_mul_pd(ay, nx)), gi));
            _mm256_store_pd(fk[0], _mm256_mul_pd(_mm256_fmsub_pd(cy, nz, _mm256_mul_pd(cz, ny)), gk));
            _mm256_store_pd(fk[1], _mm256_mul_pd(_mm256_fmsub_pd(cz, nx, _mm256_mul_pd(cx, nz)), gk));
            _mm256_store_pd(fk[2], _mm256_mul_pd(_mm256_fmsub_pd(cx, ny, _mm256_mul_pd(cy, nx)), gk));
            for (int l = 0; l < 4; l++)
                for (int c = 0; c < 3; c++) {
                    O[3 * q[l].i + c] += fi[c][l];
                    O[3 * q[l].k + c] += fk[c][l];
                    O[3 * q[l].j + c] -= fi[c][l] + fk[c][l];
                }
        }
        alignas(32) double eb[4];
        _mm256_store_pd(eb, ev);
        e += (eb[0] + eb[1]) + (eb[2] + eb[3]);
#endif
        for (; m < a1; m++)
            e += angleOne(x, out, m, hs);
        return e;
    }

#if defined(__AVX2__) && defined(__FMA__)
    // atanSmall on four lanes (same coefficients, same evaluation order).
    static __m256d atanSmall4(__m256d t) {
        auto c = [](double v) { return _mm256_set1_pd(v); };
        const __m256d z = _mm256_mul_pd(t, t);
        __m256d p = _mm256_fmadd_pd(c(-8.750608600031904122785e-1), z, c(-1.615753718733365076637e1));
        p = _mm256_fmadd_pd(p, z, c(-7.500855792314704667340e1));
        p = _mm256_fmadd_pd(p, z, c(-1.228866684490136173410e2));
        p = _mm256_fmadd_pd(p, z, c(-6.485021904942025371773e1));
        __m256d q = _mm256_add_pd(z, c(2.485846490142306297962e1));
        q = _mm256_fmadd_pd(q, z, c(1.650270098316988542046e2));
        q = _mm256_fmadd_pd(q, z, c(4.328810604912902668951e2));
        q = _mm256_fmadd_pd(q, z, c(4.853903996359136964868e2));
        q = _mm256_fmadd_pd(q, z, c(1.945506571482613964425e2));
        return _mm256_fmadd_pd(_mm256_mul_pd(t, z), _mm256_div_pd(p, q), t);
    }
#endif

    template <class T>
    static std::pair<size_t, size_t> slice(const std::vector<T>& v, int t, int nt) {
        return {v.size() * t / nt, v.size() * (t + 1) / nt};
    }
    double compute(const std::vector<Vec3>& x, std::vector<Vec3>& out, int t, int nt, double hs, double cs) const {
        double e = 0.0;
        auto [b0, b1] = slice(bonds, t, nt);
        for (size_t m = b0; m < b1; m++) {
            const Bond& q = bonds[m];
            const Vec3 d = x[q.j] - x[q.i];
            const double r = std::sqrt(d.dot(d)), dr = r - q.b;
            e += 0.5 * q.k * dr * dr;
            const Vec3 fj = d * (-q.k * dr / r);
            out[q.j] += fj;
            out[q.i] -= fj;
        }
        if (hs != 0.0) {
            auto [a0, a1] = slice(owner->angles, t, nt);
            e += angleRange(x, out, a0, a1, hs);
        }
        if (cs != 0.0) {
            const double wca = std::pow(2.0, 1.0 / 6.0);
            auto [c0, c1] = slice(cores, t, nt);
            for (size_t m = c0; m < c1; m++) {
                const Core& q = cores[m];
                const Vec3 d = x[q.j] - x[q.i];
                const double r2 = d.dot(d), rc = wca * q.s;
                if (r2 >= rc * rc)
                    continue;
                const double sr2 = q.s * q.s / r2, sr6 = sr2 * sr2 * sr2, eps = cs * q.e;
                e += 4.0 * eps * (sr6 * sr6 - sr6 + 0.25);
                const Vec3 fj = d * (24.0 * eps * (2.0 * sr6 * sr6 - sr6) / r2);
                out[q.j] += fj;
                out[q.i] -= fj;
            }
        }
        return e;
    }
    std::vector<Bond> bonds;
    const GrainBondedForce* owner = nullptr;  // its angles (L and C live)
    std::vector<Core> cores;
    std::vector<double> cos0, sin0;  // of each angle's theta0 (fixed)
    std::string hardnessName, coreName;
    std::vector<std::vector<Vec3>> buffers;
    std::vector<double> energies;
    SliceRanges ranges;  // beads each work slice writes
};

class GrainBondedForceImpl : public ForceImpl {
public:
    explicit GrainBondedForceImpl(const GrainBondedForce& owner) : owner(owner) {}
    void initialize(ContextImpl& context) override {
        kernel = context.getPlatform().createKernel(KERNEL_NAME, context);
        kernel.getAs<CalcGrainBondedKernel>().initialize(owner);
    }
    const Force& getOwner() const override { return owner; }
    void updateContextState(ContextImpl&, bool&) override {}
    double calcForcesAndEnergy(ContextImpl& context, bool includeForces, bool includeEnergy, int groups) override {
        if ((groups & (1 << owner.getForceGroup())) == 0)
            return 0.0;
        return kernel.getAs<CalcGrainBondedKernel>().execute(context, includeForces, includeEnergy);
    }
    std::map<std::string, double> getDefaultParameters() override {
        std::map<std::string, double> out;
        if (!owner.angles.empty() || owner.linear)  // a linear force declares its strength even with no angles
            out[owner.hardnessName] = owner.hardnessStrength;
        if (!owner.cores.empty())
            out[owner.coreName] = owner.coreStrength;
        return out;
    }
    std::vector<std::string> getKernelNames() override { return {KERNEL_NAME}; }
    std::vector<std::pair<int, int>> getBondedParticles() const override {
        std::vector<std::pair<int, int>> out;
        for (const Bond& b : owner.bonds)
            out.emplace_back(b.i, b.j);
        return out;
    }
private:
    const GrainBondedForce& owner;
    Kernel kernel;
};

ForceImpl* GrainBondedForce::createImpl() const { return new GrainBondedForceImpl(*this); }

class GrainBondedKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl&) const override {
        if (name == KERNEL_NAME)
            return new CalcGrainBondedKernel(name, platform);
        throw OpenMMException("riceomm GrainBondedForce: unknown kernel " + name);
    }
};

// Serialised form: <Force type="RiceommGrainBondedForce" version="1" forceGroup=.. name=..
//   hardness_strength=.. core_strength=.. hardness_name=.. core_name=.. [linear="1"]> <Bonds><Bond i j b k/>..
//   </Bonds> <Angles><Angle i j k t0 K [L C]/>..</Angles> (L, C where linear) <Cores><Core i j s e/>..</Cores>
//   </Force>
class GrainBondedForceProxy : public SerializationProxy {
public:
    GrainBondedForceProxy() : SerializationProxy("RiceommGrainBondedForce") {}
    void serialize(const void* object, SerializationNode& node) const override {
        const auto& f = *reinterpret_cast<const GrainBondedForce*>(object);
        node.setIntProperty("version", 1);
        node.setIntProperty("forceGroup", f.getForceGroup());
        node.setStringProperty("name", f.getName());
        node.setDoubleProperty(HARDNESS, f.hardnessStrength);
        node.setDoubleProperty(CORE, f.coreStrength);
        node.setStringProperty("hardness_name", f.hardnessName);
        node.setStringProperty("core_name", f.coreName);
        if (f.linear)  // absent: the XML of a force without linear terms is version 1's as before
            node.setIntProperty("linear", 1);
        SerializationNode& bonds = node.createChildNode("Bonds");
        for (const Bond& b : f.bonds)
            bonds.createChildNode("Bond").setIntProperty("i", b.i).setIntProperty("j", b.j)
                .setDoubleProperty("b", b.b).setDoubleProperty("k", b.k);
        SerializationNode& angles = node.createChildNode("Angles");
        for (const Angle& a : f.angles) {
            SerializationNode& n = angles.createChildNode("Angle").setIntProperty("i", a.i).setIntProperty("j", a.j)
                .setIntProperty("k", a.k).setDoubleProperty("t0", a.t0).setDoubleProperty("K", a.K);
            if (f.linear)
                n.setDoubleProperty("L", a.L).setDoubleProperty("C", a.C);
        }
        SerializationNode& cores = node.createChildNode("Cores");
        for (const Core& c : f.cores)
            cores.createChildNode("Core").setIntProperty("i", c.i).setIntProperty("j", c.j)
                .setDoubleProperty("s", c.s).setDoubleProperty("e", c.e);
    }
    void* deserialize(const SerializationNode& node) const override {
        if (node.getIntProperty("version") != 1)
            throw OpenMMException("RiceommGrainBondedForce: unsupported version");
        auto* f = new GrainBondedForce();
        try {
            f->setForceGroup(node.getIntProperty("forceGroup", 0));
            f->setName(node.getStringProperty("name", "GrainBonded"));
            f->hardnessStrength = node.getDoubleProperty(HARDNESS, 1.0);
            f->coreStrength = node.getDoubleProperty(CORE, 1.0);
            f->hardnessName = node.getStringProperty("hardness_name", HARDNESS);
            f->coreName = node.getStringProperty("core_name", CORE);
            f->linear = node.getIntProperty("linear", 0) != 0;
            if (f->hardnessName.empty() || f->coreName.empty() || f->hardnessName == f->coreName)
                throw OpenMMException("RiceommGrainBondedForce: hardness_name and core_name must be two names");
            for (const SerializationNode& b : node.getChildNode("Bonds").getChildren())
                f->bonds.push_back({b.getIntProperty("i"), b.getIntProperty("j"), b.getDoubleProperty("b"),
                                    b.getDoubleProperty("k")});
            for (const SerializationNode& a : node.getChildNode("Angles").getChildren()) {
                if (!f->linear && (a.hasProperty("L") || a.hasProperty("C")))
                    throw OpenMMException("RiceommGrainBondedForce: an Angle with L or C in a force without linear=\"1\"");
                f->angles.push_back({a.getIntProperty("i"), a.getIntProperty("j"), a.getIntProperty("k"),
                                     a.getDoubleProperty("t0"), a.getDoubleProperty("K"),
                                     f->linear ? a.getDoubleProperty("L") : 0.0, f->linear ? a.getDoubleProperty("C") : 0.0});
            }
            for (const SerializationNode& c : node.getChildNode("Cores").getChildren())
                f->cores.push_back({c.getIntProperty("i"), c.getIntProperty("j"), c.getDoubleProperty("s"),
                                    c.getDoubleProperty("e")});
        } catch (...) {
            delete f;
            throw;
        }
        return f;
    }
};

int registerGrainPairForce();  // grain_pairs.cpp
void registerGrainLangevinIntegrator();  // grain_langevin.cpp

}  // namespace riceomm

// Set the linear terms L [epsilon/rad] and C [epsilon] of angle rows `rows` (n) of the GrainBondedForce at
// `force` (a SWIG wrapper's pointer); its Contexts use them at their next evaluation. 0, or -1 for another
// force, a row out of range, or a force built without linear terms (its kernels skip them).
extern "C" int riceomm_bonded_force_set_angle_linear(void* force, const int* rows, const double* L, const double* C,
                                                     int n) {
    auto* f = dynamic_cast<riceomm::GrainBondedForce*>(reinterpret_cast<OpenMM::Force*>(force));
    if (f == nullptr || n < 0 || !f->linear)
        return -1;
    for (int m = 0; m < n; m++)
        if (rows[m] < 0 || rows[m] >= (int) f->angles.size())
            return -1;
    for (int m = 0; m < n; m++) {
        f->angles[rows[m]].L = L[m];
        f->angles[rows[m]].C = C[m];
    }
    return 0;
}

extern "C" void riceomm_set_threads(int n) { riceomm::threadOverride().store(n > 0 ? n : 0); }

extern "C" int riceomm_register() {
    static bool done = false;
    if (done)
        return 0;
    const int registered = riceomm::registerOnReferenceAndCpu<riceomm::GrainBondedKernelFactory>(riceomm::KERNEL_NAME);
    SerializationProxy::registerProxy(typeid(riceomm::GrainBondedForce), new riceomm::GrainBondedForceProxy());
    riceomm::registerGrainPairForce();
    riceomm::registerGrainLangevinIntegrator();
    done = true;
    return registered;
}
