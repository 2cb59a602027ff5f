// CGAL's point-set smoothers on a cloud written by msdenoise-gen, the peers
// of the shapes' quality table (tools/quality_shapes.sh builds and runs it).
//
//   cgal_smooth jet IN.ply OUT.ply K [ITERATIONS]
//   cgal_smooth bilateral IN.ply OUT.ply K [ITERATIONS [SHARPNESS_DEG]]
//
// IN.ply: binary little-endian, vertex properties x y z gt_x gt_y gt_z
// in_x in_y in_z, all double (msdenoise-gen's layout, as tools/pcl/pcl_mls
// reads it). OUT.ply: the same layout with x y z replaced by the smoothed
// positions, so msdenoise-eval can score it.
// jet: jet_smooth_point_set (a degree-2 jet fitted to the K nearest
// neighbours, each point projected onto its jet), ITERATIONS times
// (default 1).
// bilateral: normals from jet_estimate_normals (K neighbours), then
// bilateral_smooth_point_set (K neighbours, sharpness angle default 25°,
// CGAL's example), ITERATIONS times (default 3, CGAL's example); each
// iteration updates positions and normals.
// Parallel over TBB. Prints the seconds of the smoothing on stdout.
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/bilateral_smooth_point_set.h>
#include <CGAL/jet_estimate_normals.h>
#include <CGAL/jet_smooth_point_set.h>
#include <CGAL/property_map.h>
#include <CGAL/tags.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;
using Vector = Kernel::Vector_3;
using PointWithNormal = std::pair<Point, Vector>;
using Concurrency = CGAL::Parallel_if_available_tag;

const char* kLayout[9] = {"x", "y", "z", "gt_x", "gt_y", "gt_z", "in_x", "in_y", "in_z"};

[[noreturn]] void fail(const std::string& what) {
    std::cerr << "cgal_smooth: " << what << "\n";
    std::exit(1);
}

// Reads the header and the records; fails on anything but the generator's layout.
std::vector<double> read_ply(const std::string& path, std::string& header) {
    std::ifstream in(path, std::ios::binary);
    if (!in) fail(path + ": cannot open");
    std::string line;
    size_t count = 0;
    int prop = 0;
    while (std::getline(in, line)) {
        header += line + "\n";
        std::istringstream s(line);
        std::string w, a, b;
        s >> w;
        if (w == "format" && (s >> a, a != "binary_little_endian")) fail(path + ": not binary little-endian");
        if (w == "element" && (s >> a >> count, a != "vertex")) fail(path + ": first element is not vertex");
        if (w == "property") {
            s >> a >> b;
            if (prop >= 9 || a != "double" || b != kLayout[prop]) fail(path + ": not msdenoise-gen's vertex layout");
            ++prop;
        }
        if (w == "end_header") break;
    }
    if (prop != 9 || count == 0) fail(path + ": not msdenoise-gen's vertex layout");
    std::vector<double> rec(count * 9);
    if (!in.read(reinterpret_cast<char*>(rec.data()), rec.size() * sizeof(double))) fail(path + ": truncated");
    return rec;
}

int positive(const char* text, const char* what) {
    int v = std::atoi(text);
    if (v < 1) fail(std::string(what) + " must be a positive integer, got '" + text + "'");
    return v;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 5) fail("usage: cgal_smooth jet|bilateral IN.ply OUT.ply K [ITERATIONS [SHARPNESS_DEG]]");
    const std::string method = argv[1];
    if (method != "jet" && method != "bilateral") fail("method must be jet or bilateral, got '" + method + "'");
    const int k = positive(argv[4], "K");
    const int iterations = argc > 5 ? positive(argv[5], "ITERATIONS") : (method == "jet" ? 1 : 3);
    const double sharpness = argc > 6 ? std::atof(argv[6]) : 25.0;
    if (!(sharpness > 0.0 && sharpness < 90.0)) fail("SHARPNESS_DEG must be in (0, 90)");
    std::string header;
    std::vector<double> rec = read_ply(argv[2], header);
    const size_t n = rec.size() / 9;

    std::vector<PointWithNormal> pts(n);
    for (size_t i = 0; i < n; ++i) pts[i].first = Point(rec[9 * i], rec[9 * i + 1], rec[9 * i + 2]);
    auto t0 = std::chrono::steady_clock::now();
    const auto params = CGAL::parameters::point_map(CGAL::First_of_pair_property_map<PointWithNormal>())
                            .normal_map(CGAL::Second_of_pair_property_map<PointWithNormal>());
    if (method == "jet") {
        for (int it = 0; it < iterations; ++it) CGAL::jet_smooth_point_set<Concurrency>(pts, k, params);
    } else {
        CGAL::jet_estimate_normals<Concurrency>(pts, k, params);
        for (int it = 0; it < iterations; ++it) {
            CGAL::bilateral_smooth_point_set<Concurrency>(pts, k, params.sharpness_angle(sharpness));
        }
    }
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    // The smoothers keep the order and the count of the points.
    for (size_t i = 0; i < n; ++i) {
        rec[9 * i] = pts[i].first.x();
        rec[9 * i + 1] = pts[i].first.y();
        rec[9 * i + 2] = pts[i].first.z();
    }
    std::string tmp = std::string(argv[3]) + ".tmp";
    {
        std::ofstream f(tmp, std::ios::binary);
        f << header;
        f.write(reinterpret_cast<const char*>(rec.data()), rec.size() * sizeof(double));
        if (!f) fail(tmp + ": cannot write");
    }
    if (std::rename(tmp.c_str(), argv[3]) != 0) fail(std::string(argv[3]) + ": cannot rename");
    std::printf("%.4f %zu\n", secs, n);
    return 0;
}
