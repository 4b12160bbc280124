// vio_gym's bridge to SchurVINS (SVO 2.0's stereo frame handler with the Schur-complement
// VIO enabled): a bridge of the native plug-in kit (adapters/native/vio_gym_native.hpp),
// like every C++ system under vio_gym.
//
// It drives the core as upstream's ROS node does (svo_ros/src/svo_interface.cpp), without
// ROS: the options come from one YAML mapping (SchurVINS's vio_stereo.yaml merged with the
// user's overrides by the Python side) read with the same keys and defaults as upstream's
// svo_ros/src/svo_factory.cpp; the cameras and the IMU from one SVO calibration file
// (written from the believed calibration, named by the mapping's calib_file). A user
// option the bridge does not read is refused when it opens (vio_gym_user_keys lists them).
// Per frame: the IMU samples go into the
// ImuHandler, then the attitude prior (from gravity before the start, the gyroscope's
// relative rotation after), then the stereo pair; a paused pipeline is restarted when
// automatic_reinitialization is set. Everything runs in the calling thread (the threaded
// depth filter and the asynchronous reprojectors are off unless the options turn them on).
//
// SchurVINS is GPL-3.0 and is built from the user's source by `vio-gym build schurvins`;
// this file includes its headers and links its library, and copies none of its code.

#include <algorithm>
#include <cmath>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "vio_gym_native.hpp"

#include <svo/common/camera.h>
#include <svo/common/frame.h>
#include <svo/common/imu_calibration.h>
#include <svo/direct/depth_filter.h>
#include <svo/direct/feature_detection_types.h>
#include <svo/frame_handler_stereo.h>
#include <svo/imu_handler.h>
#include <svo/initialization.h>
#include <svo/map.h>
#include <svo/reprojector.h>
#include <svo/stereo_triangulation.h>
#include <svo/tracker/feature_tracking_types.h>

namespace py = pybind11;

namespace {

// A flat YAML mapping of settings, read like ROS parameters with a default; it remembers
// which keys were read, so the Python side can refuse a key SVO would ignore.
class Params {
public:
  explicit Params(const std::string &path) {
    try {
      node_ = YAML::LoadFile(path);
    } catch (const std::exception &e) {
      throw std::runtime_error("SchurVINS cannot read its settings " + path + ": " + e.what());
    }
    if (!node_.IsMap()) {
      throw std::runtime_error("SchurVINS settings " + path + " are not a mapping");
    }
  }

  template <typename T> T get(const std::string &key, const T &fallback) {
    read_.insert(key);
    const YAML::Node v = node_[key];
    if (!v || v.IsNull()) {
      return fallback;
    }
    try {
      return v.as<T>();
    } catch (const std::exception &) {
      throw std::invalid_argument("SchurVINS setting " + key + " has the wrong type");
    }
  }

  bool was_read(const std::string &key) const { return read_.count(key) > 0; }

private:
  YAML::Node node_;
  std::set<std::string> read_;
};

// -- the options, with upstream's keys and defaults (svo_ros/src/svo_factory.cpp) -------------
svo::BaseOptions base_options(Params &p) {
  svo::BaseOptions o;
  o.max_n_kfs = p.get<int>("max_n_kfs", 5);
  o.use_imu = p.get<bool>("use_imu", false);
  o.trace_dir = p.get<std::string>("trace_dir", "/tmp");
  o.quality_min_fts = p.get<int>("quality_min_fts", 50);
  o.quality_max_fts_drop = p.get<int>("quality_max_drop_fts", 40);
  o.relocalization_max_trials = p.get<int>("relocalization_max_trials", 50);
  o.poseoptim_prior_lambda = p.get<double>("poseoptim_prior_lambda", 0.0);
  o.poseoptim_using_unit_sphere = p.get<bool>("poseoptim_using_unit_sphere", false);
  o.img_align_prior_lambda_rot = p.get<double>("img_align_prior_lambda_rot", 0.0);
  o.img_align_prior_lambda_trans = p.get<double>("img_align_prior_lambda_trans", 0.0);
  o.structure_optimization_max_pts = p.get<int>("structure_optimization_max_pts", 20);
  o.init_map_scale = p.get<double>("map_scale", 1.0);
  o.kfselect_criterion = p.get<std::string>("kfselect_criterion", "FORWARD") == "FORWARD"
                             ? svo::KeyframeCriterion::FORWARD
                             : svo::KeyframeCriterion::DOWNLOOKING;
  o.kfselect_min_dist = p.get<double>("kfselect_min_dist", 0.12);
  o.kfselect_numkfs_upper_thresh = p.get<int>("kfselect_numkfs_upper_thresh", 120);
  o.kfselect_numkfs_lower_thresh = p.get<double>("kfselect_numkfs_lower_thresh", 70);
  o.kfselect_min_dist_metric = p.get<double>("kfselect_min_dist_metric", 0.01);
  o.kfselect_min_angle = p.get<double>("kfselect_min_angle", 20);
  o.kfselect_min_disparity = p.get<double>("kfselect_min_disparity", 40);
  o.kfselect_min_num_frames_between_kfs = p.get<int>("kfselect_min_num_frames_between_kfs", 2);
  o.kfselect_backend_max_time_sec = p.get<double>("kfselect_backend_max_time_sec", 3.0);
  o.img_align_max_level = p.get<int>("img_align_max_level", 4);
  o.img_align_min_level = p.get<int>("img_align_min_level", 2);
  o.img_align_robustification = p.get<bool>("img_align_robustification", false);
  o.img_align_use_distortion_jacobian = p.get<bool>("img_align_use_distortion_jacobian", false);
  o.img_align_est_illumination_gain = p.get<bool>("img_align_est_illumination_gain", false);
  o.img_align_est_illumination_offset = p.get<bool>("img_align_est_illumination_offset", false);
  o.poseoptim_thresh = p.get<double>("poseoptim_thresh", 2.0);
  o.update_seeds_with_old_keyframes = p.get<bool>("update_seeds_with_old_keyframes", true);
  o.use_async_reprojectors = p.get<bool>("use_async_reprojectors", false);
  o.trace_statistics = p.get<bool>("trace_statistics", false);
  o.backend_scale_stable_thresh = p.get<double>("backend_scale_stable_thresh", 0.02);
  o.global_map_lc_timeout_sec_ = p.get<double>("global_map_timeout_sec", 2.0);
  o.window_size_ = p.get<int>("window_size", 5);
  o.obs_dev_ = p.get<double>("obs_dev", 2.0);
  return o;
}

svo::DetectorOptions detector_options(Params &p) {
  svo::DetectorOptions o;
  o.cell_size = p.get<int>("grid_size", 35);
  o.max_level = p.get<int>("n_pyr_levels", 3) - 1;
  o.threshold_primary = p.get<int>("detector_threshold_primary", 10);
  o.threshold_secondary = p.get<int>("detector_threshold_secondary", 200);
  o.threshold_shitomasi = p.get<int>("detector_threshold_shitomasi", 100);
  o.detector_type = p.get<bool>("use_edgelets", true) ? svo::DetectorType::kFastGrad : svo::DetectorType::kFast;
  return o;
}

svo::DepthFilterOptions depth_filter_options(Params &p) {
  svo::DepthFilterOptions o;
  o.max_search_level = p.get<int>("n_pyr_levels", 3) - 1;
  // upstream's default is a thread of its own; vio_gym's options file sets it false
  o.use_threaded_depthfilter = p.get<bool>("use_threaded_depthfilter", true);
  o.seed_convergence_sigma2_thresh = p.get<double>("seed_convergence_sigma2_thresh", 200.0);
  o.mappoint_convergence_sigma2_thresh = p.get<double>("mappoint_convergence_sigma2_thresh", 500.0);
  o.scan_epi_unit_sphere = p.get<bool>("scan_epi_unit_sphere", false);
  o.affine_est_offset = p.get<bool>("depth_filter_affine_est_offset", true);
  o.affine_est_gain = p.get<bool>("depth_filter_affine_est_gain", false);
  o.max_n_seeds_per_frame = static_cast<size_t>(
      static_cast<double>(p.get<int>("max_fts", 120)) * p.get<double>("max_seeds_ratio", 3.0));
  o.max_map_seeds_per_frame = static_cast<size_t>(p.get<int>("max_map_fts", 120));
  o.extra_map_points = p.get<bool>("depth_filter_extra_map_points", false);
  return o;
}

svo::InitializationOptions init_options(Params &p) {
  svo::InitializationOptions o;
  o.init_min_features = p.get<int>("init_min_features", 100);
  o.init_min_tracked = p.get<int>("init_min_tracked", 80);
  o.init_min_inliers = p.get<int>("init_min_inliers", 70);
  o.init_min_disparity = p.get<double>("init_min_disparity", 40.0);
  o.init_min_features_factor = p.get<double>("init_min_features_factor", 2.0);
  o.reproj_error_thresh = p.get<double>("reproj_err_thresh", 2.0);
  o.init_disparity_pivot_ratio = p.get<double>("init_disparity_pivot_ratio", 0.5);
  o.init_type = svo::InitializerType::kStereo;  // as svo_factory's makeStereo
  return o;
}

svo::FeatureTrackerOptions tracker_options(Params &p) {
  svo::FeatureTrackerOptions o;
  o.klt_max_level = p.get<int>("klt_max_level", 4);
  o.klt_min_level = p.get<int>("klt_min_level", 0);
  return o;
}

svo::ReprojectorOptions reprojector_options(Params &p) {
  svo::ReprojectorOptions o;
  o.max_n_kfs = p.get<int>("reprojector_max_n_kfs", 5);
  o.max_n_features_per_frame = p.get<int>("max_fts", 160);
  o.cell_size = p.get<int>("grid_size", 35);
  o.reproject_unconverged_seeds = p.get<bool>("reproject_unconverged_seeds", true);
  o.max_unconverged_seeds_ratio = p.get<double>("max_unconverged_seeds_ratio", -1.0);
  o.min_required_features = p.get<int>("quality_min_fts", 50);
  o.seed_sigma2_thresh = p.get<double>("seed_convergence_sigma2_thresh", 200.0);
  o.affine_est_offset = p.get<bool>("reprojector_affine_est_offset", true);
  o.affine_est_gain = p.get<bool>("reprojector_affine_est_gain", false);
  o.max_fixed_landmarks = p.get<int>("reprojector_max_fixed_landmarks", 50);
  o.max_n_global_kfs = p.get<int>("reprojector_max_n_global_kfs", 20);
  o.use_kfs_from_global_map = p.get<bool>("reprojector_use_kfs_from_global_map", false);
  o.fixed_lm_grid_size = p.get<int>("reprojector_fixed_lm_grid_size", 50);
  return o;
}

svo::StereoTriangulationOptions stereo_options(Params &p) {
  svo::StereoTriangulationOptions o;
  o.triangulate_n_features = p.get<int>("max_fts", 120);
  o.max_depth_inv = p.get<double>("max_depth_inv", 1.0 / 50.0);
  o.min_depth_inv = p.get<double>("min_depth_inv", 1.0 / 0.5);
  o.mean_depth_inv = p.get<double>("mean_depth_inv", 1.0 / 2.0);
  return o;
}

class Bridge {
public:
  // settings_path: the flat options mapping; its calib_file names SVO's camera + IMU
  // calibration file, its vio_gym_user_keys the options the user set
  explicit Bridge(const std::string &settings_path) {
    Params p(settings_path);
    const std::string calib_path = p.get<std::string>("calib_file", "");
    if (calib_path.empty()) {
      throw std::invalid_argument("SchurVINS settings " + settings_path + " name no calib_file");
    }
    const auto user_keys = p.get<std::vector<std::string>>("vio_gym_user_keys", {});
    cv::setNumThreads(p.get<int>("num_opencv_threads", 0));
    automatic_reinitialization_ = p.get<bool>("automatic_reinitialization", false);
    attitude_from_gravity_ = p.get<bool>("set_initial_attitude_from_gravity", true);
    if (p.get<bool>("use_ceres_backend", false) || p.get<bool>("runlc", false) ||
        p.get<bool>("use_global_map", false)) {
      throw std::invalid_argument("this build of SchurVINS has no ceres backend, loop closing or "
                                  "global map: use_ceres_backend, runlc and use_global_map must be false");
    }
    if (!p.get<bool>("pipeline_is_stereo", true)) {
      throw std::invalid_argument("vio_gym runs SchurVINS stereo: pipeline_is_stereo must be true");
    }
    svo::CameraBundle::Ptr ncam = svo::CameraBundle::loadFromYaml(calib_path);
    if (!ncam || ncam->numCameras() < 2) {
      throw std::runtime_error("SchurVINS needs two cameras in " + calib_path);
    }
    if (ncam->numCameras() > 2) {
      ncam->keepFirstNCams(2);  // as svo_factory's makeStereo (it CHECKs N < the count)
    }
    handler_ = std::make_shared<svo::FrameHandlerStereo>(
        base_options(p), depth_filter_options(p), detector_options(p), init_options(p),
        stereo_options(p), reprojector_options(p), tracker_options(p), ncam);
    svo::Transformation T_world_imuinit(
        svo::Quaternion(p.get<double>("T_world_imuinit/qw", 1.0), p.get<double>("T_world_imuinit/qx", 0.0),
                        p.get<double>("T_world_imuinit/qy", 0.0), p.get<double>("T_world_imuinit/qz", 0.0)),
        Eigen::Vector3d(p.get<double>("T_world_imuinit/tx", 0.0), p.get<double>("T_world_imuinit/ty", 0.0),
                        p.get<double>("T_world_imuinit/tz", 0.0)));
    handler_->setInitialImuPose(T_world_imuinit);
    if (!p.get<bool>("use_imu", false)) {
      throw std::invalid_argument("SchurVINS is visual-inertial: use_imu must be true");
    }
    svo::ImuCalibration imu_calib = svo::ImuHandler::loadCalibrationFromFile(calib_path);
    delay_imu_cam_ = imu_calib.delay_imu_cam;
    svo::ImuInitialization imu_init = svo::ImuHandler::loadInitializationFromFile(calib_path);
    svo::IMUHandlerOptions imu_options;
    imu_options.temporal_stationary_check = p.get<bool>("imu_temporal_stationary_check", false);
    imu_options.temporal_window_length_sec_ = p.get<double>("imu_temporal_window_length_sec", 0.5);
    imu_options.stationary_acc_sigma_thresh_ = p.get<double>("stationary_acc_sigma_thresh", 0.0);
    imu_options.stationary_gyr_sigma_thresh_ = p.get<double>("stationary_gyr_sigma_thresh", 0.0);
    imu_ = std::make_shared<svo::ImuHandler>(imu_calib, imu_init, imu_options);
    handler_->setImuHandler(imu_);
    handler_->start();
    std::string unread;
    for (const std::string &key : user_keys) {
      if (!p.was_read(key)) {
        unread += (unread.empty() ? "" : ", ") + key;
      }
    }
    if (!unread.empty()) {
      throw std::invalid_argument("SchurVINS reads no option " + unread +
                                  " (its keys are those of svo_ros/src/svo_factory.cpp)");
    }
  }

  // one IMU sample (s, rad/s, m/s^2, IMU frame, IMU clock)
  void feed_imu(const vio_gym::ImuSample &s) {
    imu_t_min_ = imu_count_ == 0 ? s.t : std::min(imu_t_min_, s.t);
    imu_t_max_ = imu_count_ == 0 ? s.t : std::max(imu_t_max_, s.t);
    ++imu_count_;
    imu_->addImuMeasurement(svo::ImuMeasurement(s.t, s.gyro, s.accel));
  }

  // a stereo pair at camera time t (s), the kit's own copies (SVO keeps the frames, image
  // pyramids, in its map). Skipped (counted in `skipped`) when the IMU samples received do
  // not bracket the frame's time (SchurVINS CHECKs that every frame it processes carries
  // IMU samples on both sides; upstream's node starts the IMU seconds before the images),
  // or when the attitude cannot be aligned with gravity yet (as the ROS node does)
  void feed_stereo(double t, const cv::Mat &left, const cv::Mat &right) {
    const int64_t t_ns = std::llround(t * 1e9);
    const double t_imu = t_ns * 1e-9 - delay_imu_cam_;
    if (imu_count_ == 0 || !(imu_t_min_ < t_imu) || imu_t_max_ < t_imu) {
      ++skipped_;
      return;
    }
    if (!set_imu_prior(t_ns)) {
      ++skipped_;
      return;
    }
    handler_->addImageBundle({left, right}, static_cast<uint64_t>(t_ns));
    ++frames_;
    if (handler_->stage() == svo::Stage::kPaused && automatic_reinitialization_) {
      handler_->start();
      ++restarts_;
    }
  }

  // the stage, the tracking quality, the IMU (body) pose in SVO's world and what the map holds
  py::dict state() {
    py::dict out;
    const svo::Stage stage = handler_->stage();
    out["stage"] = name_of([&] { return handler_->stageStr(); });
    // before SVO has processed a frame these two are unset (no name in SVO's tables)
    out["tracking_quality"] = name_of([&] { return handler_->trackingQualityStr(); });
    out["update_result"] = name_of([&] { return handler_->UpdateResultStr(); });
    out["frames"] = frames_;
    out["restarts"] = restarts_;
    out["skipped"] = skipped_;
    out["num_observations"] = (int)handler_->lastNumObservations();
    out["num_keyframes"] = (int)(handler_->map() ? handler_->map()->size() : 0);
    svo::FrameBundlePtr last = handler_->getLastFrames();
    out["num_features"] = (int)(last ? last->numFeatures() : 0);
    out["imu_ready"] = last ? last->imu_ready_ : false;
    if (stage == svo::Stage::kTracking && last) {
      out["T_W_B"] = vio_gym::as_rows(Eigen::Matrix4d(last->get_T_W_B().getTransformationMatrix()));  // plain lists
      out["timestamp_ns"] = last->getMinTimestampNanoseconds();
    } else {
      out["T_W_B"] = py::none();
    }
    return out;
  }

private:
  template <typename F> static std::string name_of(F f) {
    try {
      return f();
    } catch (const std::out_of_range &) {
      return "None";
    }
  }

  // svo_interface.cpp's setImuPrior, without the ceres backend
  bool set_imu_prior(int64_t t_ns) {
    const double t = t_ns * 1e-9;
    if (!handler_->hasStarted() && attitude_from_gravity_) {
      svo::Quaternion R_imu_world;
      if (!imu_->getInitialAttitude(t, R_imu_world)) {
        return false;
      }
      handler_->setRotationPrior(R_imu_world);
    } else if (handler_->getLastFrames()) {
      svo::Quaternion R_lastimu_newimu;
      if (imu_->getRelativeRotationPrior(handler_->getLastFrames()->getMinTimestampNanoseconds() * 1e-9, t,
                                         false, R_lastimu_newimu)) {
        handler_->setRotationIncrementPrior(R_lastimu_newimu);
      }
    }
    return true;
  }

  std::shared_ptr<svo::FrameHandlerStereo> handler_;
  std::shared_ptr<svo::ImuHandler> imu_;
  bool automatic_reinitialization_ = false;
  bool attitude_from_gravity_ = true;
  int frames_ = 0;
  int restarts_ = 0;
  int skipped_ = 0;
  long imu_count_ = 0;
  double imu_t_min_ = 0.0, imu_t_max_ = 0.0, delay_imu_cam_ = 0.0;
};

} // namespace

VIO_GYM_BRIDGE(_svo_bridge, Bridge) {
  m.doc() = "vio_gym's bridge to SchurVINS (SVO 2.0's stereo frame handler with the Schur VIO)";
  m.attr("FrameHandlerStereo") = m.attr("Estimator");  // the class under SVO's name
}
