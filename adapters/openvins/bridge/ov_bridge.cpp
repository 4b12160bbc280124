// vio_gym's bridge to OpenVINS's VioManager (ov_msckf): a bridge of the native plug-in kit
// (adapters/native/vio_gym_native.hpp), like every C++ system under vio_gym.
//
// It is a thin layer: construct a VioManager from an estimator_config.yaml (which names
// its Kalibr files), feed IMU samples and stereo pairs, and read the IMU state back. All
// conventions are converted on the Python side (vio_gym_adapters.openvins.state): this
// file hands out OpenVINS's own numbers -- the JPL quaternion q_GtoI, p_IinG in the
// OpenVINS global frame G, and the pose covariance in OpenVINS's error-state order.
//
// OpenVINS is GPL-3.0 and is built from the user's source tree by `vio-gym build
// openvins`; this file includes its headers and links its library, and copies none of it.

#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "vio_gym_native.hpp"

#include "core/VioManager.h"
#include "core/VioManagerOptions.h"
#include "state/State.h"
#include "state/StateHelper.h"
#include "types/IMU.h"
#include "types/PoseJPL.h"
#include "types/Vec.h"
#include "utils/opencv_yaml_parse.h"
#include "utils/print.h"
#include "utils/quat_ops.h"
#include "utils/sensor_data.h"

namespace py = pybind11;

namespace {

class Bridge {
public:
  // config_path: estimator_config.yaml (its relative_config_* keys name the Kalibr files)
  explicit Bridge(const std::string &config_path) {
    auto parser = std::make_shared<ov_core::YamlParser>(config_path, false);
    if (!parser->successful()) {
      throw std::runtime_error("OpenVINS cannot open its config " + config_path);
    }
    std::string verbosity = "INFO";
    parser->parse_config("verbosity", verbosity);
    ov_core::Printer::setPrintLevel(verbosity);
    ov_msckf::VioManagerOptions params;
    params.print_and_load(parser);
    // one episode is one thread of computation: the initialiser runs inline, not detached
    params.use_multi_threading_subs = false;
    params.use_multi_threading_pubs = false;
    if (!parser->successful()) {
      throw std::runtime_error("OpenVINS could not read every parameter of " + config_path +
                               " (its log names the missing ones)");
    }
    manager_ = std::make_shared<ov_msckf::VioManager>(params);
    num_cameras_ = params.state_options.num_cameras;
  }

  // one IMU sample (s, rad/s, m/s^2, IMU frame)
  void feed_imu(const vio_gym::ImuSample &s) {
    ov_core::ImuData m;
    m.timestamp = s.t;
    m.wm = s.gyro;
    m.am = s.accel;
    manager_->feed_measurement_imu(m);
  }

  // a stereo pair at camera time t (s), the kit's own copies (OpenVINS keeps the previous
  // image inside its tracker); empty masks: OpenVINS may track everywhere
  void feed_stereo(double t, const cv::Mat &left, const cv::Mat &right) {
    ov_core::CameraData m;
    m.timestamp = t;
    m.sensor_ids = {0, 1};
    m.images = {left, right};
    m.masks = {cv::Mat::zeros(left.rows, left.cols, CV_8UC1), cv::Mat::zeros(right.rows, right.cols, CV_8UC1)};
    manager_->feed_measurement_camera(m);
  }

  bool initialized() { return manager_->initialized(); }

  double initialized_time() { return manager_->initialized_time(); }

  // OpenVINS's IMU state and what the filter holds, as plain numbers
  py::dict state() {
    auto s = manager_->get_state();
    py::dict out;
    out["initialized"] = manager_->initialized();
    out["timestamp"] = s->_timestamp;
    // plain lists (vio_gym::as_list, as_rows): the state crosses to the adapter every frame
    out["q_GtoI"] = vio_gym::as_list(Eigen::Vector4d(s->_imu->quat()));   // JPL, [x y z w]
    out["p_IinG"] = vio_gym::as_list(Eigen::Vector3d(s->_imu->pos()));
    out["v_IinG"] = vio_gym::as_list(Eigen::Vector3d(s->_imu->vel()));
    out["bias_g"] = vio_gym::as_list(Eigen::Vector3d(s->_imu->bias_g()));
    out["bias_a"] = vio_gym::as_list(Eigen::Vector3d(s->_imu->bias_a()));
    out["num_slam"] = (int)s->_features_SLAM.size();
    out["num_msckf"] = (int)manager_->get_good_features_MSCKF().size();
    out["num_clones"] = (int)s->_clones_IMU.size();
    out["state_size"] = s->max_covariance_size();
    out["dt_cam_to_imu"] = s->_calib_dt_CAMtoIMU->value()(0);
    py::list intrinsics;
    for (int i = 0; i < num_cameras_; ++i) {
      intrinsics.append(vio_gym::as_list(Eigen::VectorXd(s->_cam_intrinsics.at(i)->value())));
    }
    out["cam_intrinsics"] = intrinsics;
    if (manager_->initialized()) {
      std::vector<std::shared_ptr<ov_type::Type>> pose = {s->_imu->pose()};
      // 6x6: orientation error (rad, JPL: IMU frame) then position (m, frame G)
      out["pose_covariance"] = vio_gym::as_rows(Eigen::MatrixXd(ov_msckf::StateHelper::get_marginal_covariance(s, pose)));
    } else {
      out["pose_covariance"] = py::none();
    }
    return out;
  }

private:
  std::shared_ptr<ov_msckf::VioManager> manager_;
  int num_cameras_ = 0;
};

} // namespace

VIO_GYM_BRIDGE(_ov_bridge, Bridge) {
  m.doc() = "vio_gym's bridge to OpenVINS's VioManager";
  m.attr("VioManager") = m.attr("Estimator");  // the class under OpenVINS's name
  // OpenVINS's own rotation-matrix -> JPL quaternion, so tests can check vio_gym's reading
  m.def(
      "rot_2_quat", [](const Eigen::Matrix3d &R) { return Eigen::Vector4d(ov_core::rot_2_quat(R)); },
      py::arg("R_GtoI"));
  m.def(
      "quat_2_rot", [](const Eigen::Vector4d &q) { return Eigen::Matrix3d(ov_core::quat_2_Rot(q)); },
      py::arg("q_GtoI"));
}
