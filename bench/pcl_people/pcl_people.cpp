// PCL's people detector (pcl::people::GroundBasedPeopleDetectionApp) on one organized
// XYZRGB cloud, timed: the baseline of bench/bench_core.py (issue 2, item 8).
//
//   pcl_people CLOUD.pcd --ground a,b,c,d --svm FILE.yaml [--intrinsics fx,fy,cx,cy]
//              [--runs N] [--warmup N] [--voxel 0.06] [--min-confidence -1.5]
//              [--height 1.3,2.3] [--width 0.1,8.0] [--heads 0.3]
//
// The ground is PCL's ground coefficients (camera frame, metres).  A cloud without an rgb/rgba
// field gets gray (128, 128, 128) colour: the HOG classifier needs an image.  Each run resets
// the ground (compute() refines it in place) and times setInputCloud + setGround + compute.
// Prints one JSON object: per-run times in ms (median, min, all) and the detections of the last
// run, each with PCL's confidence and whether it passes --min-confidence.
// Defaults are PCL's own (people/apps/main_ground_based_people_detection.cpp).

#include <pcl/io/pcd_io.h>
#include <pcl/people/ground_based_people_detection_app.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

using PointT = pcl::PointXYZRGB;

namespace {

[[noreturn]] void fail(const std::string& message) {
  std::cerr << "pcl_people: " << message << "\n";
  std::exit(2);
}

std::vector<float> parse_floats(const std::string& text, std::size_t count, const std::string& what) {
  std::vector<float> values;
  std::stringstream stream(text);
  std::string item;
  while (std::getline(stream, item, ',')) {
    try {
      values.push_back(std::stof(item));
    } catch (const std::exception&) {
      fail(what + ": not a number: '" + item + "'");
    }
  }
  if (values.size() != count) {
    fail(what + ": expected " + std::to_string(count) + " comma-separated numbers, got '" + text + "'");
  }
  return values;
}

bool has_field(const pcl::PCLPointCloud2& cloud, const std::string& name) {
  return std::any_of(cloud.fields.begin(), cloud.fields.end(),
                     [&](const pcl::PCLPointField& f) { return f.name == name; });
}

std::string vec3(const Eigen::Vector3f& v) {
  std::ostringstream out;
  out << "[" << v.x() << ", " << v.y() << ", " << v.z() << "]";
  return out.str();
}

}  // namespace

int main(int argc, char** argv) {
  std::string cloud_path, svm_path, ground_text;
  std::string intrinsics_text = "525,525,319.5,239.5";
  std::string height_text = "1.3,2.3", width_text = "0.1,8.0";
  int runs = 30, warmup = 2;
  float voxel = 0.06f, min_confidence = -1.5f, heads = 0.3f;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) fail(arg + " needs a value");
      return argv[++i];
    };
    if (arg == "--ground") ground_text = value();
    else if (arg == "--svm") svm_path = value();
    else if (arg == "--intrinsics") intrinsics_text = value();
    else if (arg == "--runs") runs = std::stoi(value());
    else if (arg == "--warmup") warmup = std::stoi(value());
    else if (arg == "--voxel") voxel = std::stof(value());
    else if (arg == "--min-confidence") min_confidence = std::stof(value());
    else if (arg == "--height") height_text = value();
    else if (arg == "--width") width_text = value();
    else if (arg == "--heads") heads = std::stof(value());
    else if (!arg.empty() && arg[0] == '-') fail("unknown option " + arg);
    else if (cloud_path.empty()) cloud_path = arg;
    else fail("more than one cloud given");
  }
  if (cloud_path.empty() || svm_path.empty() || ground_text.empty()) {
    fail("usage: pcl_people CLOUD.pcd --ground a,b,c,d --svm FILE.yaml [--intrinsics fx,fy,cx,cy] [--runs N]");
  }
  if (runs < 1 || warmup < 0) fail("--runs must be >= 1 and --warmup >= 0");
  const std::vector<float> g = parse_floats(ground_text, 4, "--ground");
  const std::vector<float> k = parse_floats(intrinsics_text, 4, "--intrinsics");
  const std::vector<float> h = parse_floats(height_text, 2, "--height");
  const std::vector<float> w = parse_floats(width_text, 2, "--width");

  pcl::PCLPointCloud2 blob;
  if (pcl::io::loadPCDFile(cloud_path, blob) != 0) fail("cannot read " + cloud_path);
  const bool has_colour = has_field(blob, "rgb") || has_field(blob, "rgba");
  pcl::PointCloud<PointT>::Ptr cloud(new pcl::PointCloud<PointT>);
  pcl::fromPCLPointCloud2(blob, *cloud);
  if (!cloud->isOrganized()) fail(cloud_path + " is not an organized cloud (height 1)");
  if (!has_colour) {
    for (auto& p : cloud->points) p.r = p.g = p.b = 128;
  }

  pcl::people::PersonClassifier<pcl::RGB> classifier;
  if (!classifier.loadSVMFromFile(svm_path)) fail("cannot read the SVM " + svm_path);
  Eigen::Matrix3f intrinsics;
  intrinsics << k[0], 0.0f, k[2], 0.0f, k[1], k[3], 0.0f, 0.0f, 1.0f;

  pcl::people::GroundBasedPeopleDetectionApp<PointT> detector;
  detector.setVoxelSize(voxel);
  detector.setIntrinsics(intrinsics);
  detector.setClassifier(classifier);
  detector.setPersonClusterLimits(h[0], h[1], w[0], w[1]);
  detector.setMinimumDistanceBetweenHeads(heads);

  std::vector<pcl::people::PersonCluster<PointT>> clusters;
  std::vector<double> times_ms;
  for (int run = 0; run < warmup + runs; ++run) {
    Eigen::VectorXf ground(4);
    ground << g[0], g[1], g[2], g[3];
    clusters.clear();
    const auto start = std::chrono::steady_clock::now();
    detector.setInputCloud(cloud);
    detector.setGround(ground);
    if (!detector.compute(clusters)) fail("compute() failed");
    const auto stop = std::chrono::steady_clock::now();
    if (run >= warmup) times_ms.push_back(std::chrono::duration<double, std::milli>(stop - start).count());
  }
  std::vector<double> sorted = times_ms;
  std::sort(sorted.begin(), sorted.end());
  const std::size_t n = sorted.size();
  const double median = n % 2 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);

  std::ostringstream out;
  out.precision(6);
  out << "{\"cloud\": \"" << cloud_path << "\", \"width\": " << cloud->width << ", \"height\": " << cloud->height
      << ", \"has_colour\": " << (has_colour ? "true" : "false") << ", \"runs\": " << n
      << ", \"median_ms\": " << median << ", \"min_ms\": " << sorted.front() << ", \"times_ms\": [";
  for (std::size_t i = 0; i < n; ++i) out << (i ? ", " : "") << times_ms[i];
  const Eigen::VectorXf refined = detector.getGround();
  out << "], \"ground_refined\": [" << refined(0) << ", " << refined(1) << ", " << refined(2) << ", "
      << refined(3) << "], \"min_confidence\": " << min_confidence << ", \"detections\": [";
  for (std::size_t i = 0; i < clusters.size(); ++i) {
    auto& c = clusters[i];
    out << (i ? ", " : "") << "{\"confidence\": " << c.getPersonConfidence()
        << ", \"is_person\": " << (c.getPersonConfidence() > min_confidence ? "true" : "false")
        << ", \"centre_m\": " << vec3(c.getTCenter()) << ", \"top_m\": " << vec3(c.getTTop())
        << ", \"bottom_m\": " << vec3(c.getTBottom()) << ", \"height_m\": " << c.getHeight()
        << ", \"distance_m\": " << c.getDistance() << ", \"n_points\": " << c.getNumberPoints() << "}";
  }
  out << "]}";
  std::cout << out.str() << std::endl;
  return 0;
}
