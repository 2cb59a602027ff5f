// PCL's moving least squares on a cloud written by msdenoise-gen: the
// comparison the README's speed figures are set against, measured on the
// same machine in the same minute (tools/compare_pcl.sh builds and runs it).
//
//   pcl_mls IN.ply OUT.ply RADIUS [THREADS]
//
// IN.ply: binary little-endian, vertex properties x y z gt_x gt_y gt_z
// in_x in_y in_z, all double (msdenoise-gen's layout). OUT.ply: the same
// layout with x y z replaced by MLS's projections, so msdenoise-eval can
// score it. MLS: polynomial order 2, projection of each input point
// (no upsampling), its own kd-tree, THREADS threads (default 2).
// Prints the seconds of the MLS call (tree and fits) on stdout.
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/mls.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace {

const char* kLayout[9] = {"x", "y", "z", "gt_x", "gt_y", "gt_z", "in_x", "in_y", "in_z"};

[[noreturn]] void fail(const std::string& what) {
    std::cerr << "pcl_mls: " << what << "\n";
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

}  // namespace

int main(int argc, char** argv) {
    if (argc < 4) fail("usage: pcl_mls IN.ply OUT.ply RADIUS [THREADS]");
    const double radius = std::atof(argv[3]);
    const int threads = argc > 4 ? std::atoi(argv[4]) : 2;
    std::string header;
    std::vector<double> rec = read_ply(argv[1], header);
    const size_t n = rec.size() / 9;

    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    cloud->resize(n);
    for (size_t i = 0; i < n; ++i) {
        (*cloud)[i] = pcl::PointXYZ(float(rec[9 * i]), float(rec[9 * i + 1]), float(rec[9 * i + 2]));
    }
    auto t0 = std::chrono::steady_clock::now();
    pcl::MovingLeastSquares<pcl::PointXYZ, pcl::PointXYZ> mls;
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    mls.setInputCloud(cloud);
    mls.setSearchMethod(tree);
    mls.setSearchRadius(radius);
    mls.setPolynomialOrder(2);
    mls.setComputeNormals(false);
    mls.setNumberOfThreads(threads);
    pcl::PointCloud<pcl::PointXYZ> out;
    mls.process(out);
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    // Each output point replaces its input point; an input point MLS left
    // out (too few neighbours) keeps its noisy position.
    pcl::PointIndicesPtr idx = mls.getCorrespondingIndices();
    if (!idx || idx->indices.size() != out.size()) fail("MLS returned no correspondence to the input");
    for (size_t o = 0; o < out.size(); ++o) {
        size_t i = idx->indices[o];
        rec[9 * i] = out[o].x;
        rec[9 * i + 1] = out[o].y;
        rec[9 * i + 2] = out[o].z;
    }
    std::string tmp = std::string(argv[2]) + ".tmp";
    {
        std::ofstream f(tmp, std::ios::binary);
        f << header;
        f.write(reinterpret_cast<const char*>(rec.data()), rec.size() * sizeof(double));
        if (!f) fail(tmp + ": cannot write");
    }
    if (std::rename(tmp.c_str(), argv[2]) != 0) fail(std::string(argv[2]) + ": cannot rename");
    std::printf("%.4f %zu %zu\n", secs, out.size(), n);
    return 0;
}
