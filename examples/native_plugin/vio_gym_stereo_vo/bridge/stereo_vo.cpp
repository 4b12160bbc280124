// A small real stereo visual odometry, fused with the gyroscope, as a vio_gym agent.
//
// Per stereo pair (both images rectified once with OpenCV's stereoRectify, so any stereo
// rotation -- a rolled right camera too -- becomes a row-aligned pinhole pair):
//   1. the landmarks seen in the previous left image are tracked into this one (pyramidal
//      KLT, forward-backward checked);
//   2. the camera pose is solved by PnP RANSAC against their 3-D map points, started from
//      the gyroscope's prediction (the rotation integrated over the frame interval) and a
//      constant-velocity position;
//   3. a PnP pose far from that prediction is rejected (a wrong solution, not a motion);
//      the rotation is fused with the gyroscope's (a fixed blend of the two on SO(3)), and
//      a frame whose PnP fails is propagated by the gyroscope and the last velocity;
//   4. new corners are detected away from the tracked ones, matched into the right image
//      along the row (KLT), triangulated from their disparity and added to the map.
// The world frame is gravity-aligned from the accelerometer at the first frame.
//
// Everything the vio_gym kit needs is the four members below and VIO_GYM_BRIDGE.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "vio_gym_native.hpp"  // first: it brings Eigen, which opencv2/core/eigen.hpp needs

#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

namespace {

Eigen::Matrix3d so3_exp(const Eigen::Vector3d &w) {
  double a = w.norm();
  if (a < 1e-12) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

Eigen::Vector3d so3_log(const Eigen::Matrix3d &R) {
  Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Eigen::Matrix4d read_T(const cv::FileStorage &fs, const char *key) {
  std::vector<double> v;
  fs[key] >> v;
  if (v.size() != 16) throw std::runtime_error(std::string(key) + " must have 16 numbers");
  Eigen::Matrix4d T;
  for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = v[(size_t)i];
  return T;
}

struct Camera {
  cv::Mat K, D;
  std::string model;
  Eigen::Matrix4d T_B_C;
};

Camera read_camera(const cv::FileStorage &fs, const std::string &name) {
  Camera c;
  std::vector<double> k, d;
  fs[name + "_intrinsics"] >> k;
  fs[name + "_distortion"] >> d;
  fs[name + "_model"] >> c.model;
  if (k.size() != 4) throw std::runtime_error(name + "_intrinsics must be [fx, fy, cx, cy]");
  c.K = (cv::Mat_<double>(3, 3) << k[0], 0, k[2], 0, k[1], k[3], 0, 0, 1);
  c.D = cv::Mat(d, true).reshape(1, 1);
  if (c.model == "none") c.D = cv::Mat::zeros(1, 4, CV_64F);
  c.T_B_C = read_T(fs, (name + "_T_B_C").c_str());
  return c;
}

struct Landmark {
  cv::Point2f px;   // where it was seen in the last left (rectified) image
  Eigen::Vector3d p_W;
};

}  // namespace

class StereoVO {
public:
  explicit StereoVO(const std::string &config_path) {
    cv::setNumThreads(0);  // one thread of computation: repeatable and fair on shared CPUs
    cv::FileStorage fs(config_path, cv::FileStorage::READ);
    if (!fs.isOpened()) throw std::runtime_error("stereo_vo cannot open " + config_path);
    int w = (int)fs["width"], h = (int)fs["height"];
    size_ = cv::Size(w, h);
    Camera c0 = read_camera(fs, "cam0"), c1 = read_camera(fs, "cam1");
    if (c0.model != c1.model) throw std::runtime_error("both cameras must have one distortion model");
    max_features_ = (int)fs["max_features"];
    min_distance_ = (double)fs["min_distance"];
    min_inliers_ = (int)fs["min_inliers"];
    ransac_px_ = (double)fs["ransac_px"];
    gyro_weight_ = (double)fs["gyro_weight"];
    max_depth_ = (double)fs["max_depth"];
    max_lost_frames_ = (int)fs["max_lost_frames"];
    max_rot_jump_ = (double)fs["max_rot_jump_deg"] * M_PI / 180.0;
    max_trans_jump_ = (double)fs["max_trans_jump"];

    // cam1 in cam0 -> OpenCV's (R, T): X1 = R X0 + T
    Eigen::Matrix4d T_C1_C0 = c1.T_B_C.inverse() * c0.T_B_C;
    cv::Mat R, T, R0, R1, P0, P1, Q;
    cv::eigen2cv(Eigen::Matrix3d(T_C1_C0.block<3, 3>(0, 0)), R);
    cv::eigen2cv(Eigen::Vector3d(T_C1_C0.block<3, 1>(0, 3)), T);
    if (c0.model == "equidistant") {
      cv::fisheye::stereoRectify(c0.K, c0.D, c1.K, c1.D, size_, R, T, R0, R1, P0, P1, Q,
                                 cv::CALIB_ZERO_DISPARITY, size_, 0.0, 1.0);
      cv::fisheye::initUndistortRectifyMap(c0.K, c0.D, R0, P0, size_, CV_16SC2, map0x_, map0y_);
      cv::fisheye::initUndistortRectifyMap(c1.K, c1.D, R1, P1, size_, CV_16SC2, map1x_, map1y_);
    } else {
      cv::stereoRectify(c0.K, c0.D, c1.K, c1.D, size_, R, T, R0, R1, P0, P1, Q,
                        cv::CALIB_ZERO_DISPARITY, 0.0, size_);
      cv::initUndistortRectifyMap(c0.K, c0.D, R0, P0, size_, CV_16SC2, map0x_, map0y_);
      cv::initUndistortRectifyMap(c1.K, c1.D, R1, P1, size_, CV_16SC2, map1x_, map1y_);
    }
    f_ = P0.at<double>(0, 0);
    cx_ = P0.at<double>(0, 2);
    cy_ = P0.at<double>(1, 2);
    baseline_ = -P1.at<double>(0, 3) / P1.at<double>(0, 0);  // signed: disparity has its sign
    K_ = (cv::Mat_<double>(3, 3) << f_, 0, cx_, 0, f_, cy_, 0, 0, 1);
    // the rectified left camera ("R") in the IMU frame: X_R = R0 X_C0
    Eigen::Matrix3d R0e;
    cv::cv2eigen(R0, R0e);
    Eigen::Matrix4d T_C0_R = Eigen::Matrix4d::Identity();
    T_C0_R.block<3, 3>(0, 0) = R0e.transpose();
    T_B_R_ = c0.T_B_C * T_C0_R;
    T_R_B_ = T_B_R_.inverse();
  }

  void feed_imu(const vio_gym::ImuSample &s) {
    if (have_imu_) {
      double dt = s.t - last_imu_t_;
      if (dt > 0 && dt < 0.5) dR_ = dR_ * so3_exp(0.5 * (s.gyro + last_gyro_) * dt);
    }
    if (!initialized_) {
      accel_sum_ += s.accel;
      ++accel_n_;
    }
    last_imu_t_ = s.t;
    last_gyro_ = s.gyro;
    have_imu_ = true;
  }

  void feed_stereo(double t, const cv::Mat &left, const cv::Mat &right) {
    cv::Mat L, R;
    cv::remap(left, L, map0x_, map0y_, cv::INTER_LINEAR);
    cv::remap(right, R, map1x_, map1y_, cv::INTER_LINEAR);
    tracked_ = inliers_ = added_ = 0;
    if (!initialized_) {
      start_pose();
    } else {
      track(L, t);
    }
    dR_.setIdentity();
    add_landmarks(L, R);
    if (!initialized_ && (int)landmarks_.size() >= min_inliers_) {
      initialized_ = true;
    }
    prev_ = L;
    prev_t_ = t;
  }

  vio_gym::State state() const {
    vio_gym::State s;
    if (!initialized_) {
      s.status = vio_gym::Tracking::NOT_INITIALIZED;
    } else {
      s.status = lost_frames_ > max_lost_frames_ ? vio_gym::Tracking::LOST : vio_gym::Tracking::OK;
    }
    s.T_world_body = T_W_B_;
    s.diagnostics = {{"landmarks", (double)landmarks_.size()}, {"tracked", (double)tracked_},
                     {"inliers", (double)inliers_}, {"added", (double)added_},
                     {"pnp_failures", (double)pnp_failures_}, {"pnp_rejected", (double)rejected_}};
    return s;
  }

private:
  void start_pose() {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    if (accel_n_ > 0) {  // gravity-aligned: the mean specific force points up (+z)
      Eigen::Vector3d a = accel_sum_ / accel_n_;
      T.block<3, 3>(0, 0) = Eigen::Quaterniond::FromTwoVectors(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    }
    T_W_B_ = T;
    v_W_.setZero();
  }

  Eigen::Matrix4d T_W_R() const { return T_W_B_ * T_B_R_; }

  void track(const cv::Mat &L, double t) {
    double dt = std::max(t - prev_t_, 1e-3);
    // the prediction: gyroscope rotation, constant velocity
    Eigen::Matrix4d T_pred = Eigen::Matrix4d::Identity();
    T_pred.block<3, 3>(0, 0) = T_W_B_.block<3, 3>(0, 0) * dR_;
    T_pred.block<3, 1>(0, 3) = T_W_B_.block<3, 1>(0, 3) + v_W_ * dt;
    bool ok = false;
    Eigen::Matrix4d T_new = T_pred;
    std::vector<Landmark> kept;
    if (!landmarks_.empty()) {
      std::vector<cv::Point2f> p0, p1, back;
      for (const auto &l : landmarks_) p0.push_back(l.px);
      std::vector<uchar> st, st_back;
      std::vector<float> err;
      cv::calcOpticalFlowPyrLK(prev_, L, p0, p1, st, err, cv::Size(21, 21), 3);
      cv::calcOpticalFlowPyrLK(L, prev_, p1, back, st_back, err, cv::Size(21, 21), 3);
      std::vector<cv::Point3d> obj;
      std::vector<cv::Point2d> img;
      std::vector<size_t> idx;
      cv::Rect inside(0, 0, size_.width, size_.height);
      for (size_t i = 0; i < p0.size(); ++i) {
        if (!st[i] || !st_back[i] || cv::norm(back[i] - p0[i]) > 1.0 || !inside.contains(p1[i])) continue;
        const Eigen::Vector3d &p = landmarks_[i].p_W;
        obj.emplace_back(p.x(), p.y(), p.z());
        img.emplace_back(p1[i].x, p1[i].y);
        idx.push_back(i);
      }
      tracked_ = (int)obj.size();
      if ((int)obj.size() >= min_inliers_) {
        Eigen::Matrix4d T_R_W = (T_pred * T_B_R_).inverse();
        cv::Mat Rcw, rvec, tvec;
        cv::eigen2cv(Eigen::Matrix3d(T_R_W.block<3, 3>(0, 0)), Rcw);
        cv::Rodrigues(Rcw, rvec);
        cv::eigen2cv(Eigen::Vector3d(T_R_W.block<3, 1>(0, 3)), tvec);
        std::vector<int> in;
        bool solved = cv::solvePnPRansac(obj, img, K_, cv::noArray(), rvec, tvec, true, 100,
                                         (float)ransac_px_, 0.99, in, cv::SOLVEPNP_ITERATIVE);
        bool plausible = false;
        if (solved && (int)in.size() >= min_inliers_) {
          // the IMU's say: a PnP pose far from the gyroscope / constant-velocity prediction
          // is a wrong solution (a mirrored or mismatched set), not a motion
          cv::Mat Rtest;
          cv::Rodrigues(rvec, Rtest);
          Eigen::Matrix3d Rt;
          Eigen::Vector3d tt;
          cv::cv2eigen(Rtest, Rt);
          cv::cv2eigen(tvec, tt);
          Eigen::Matrix4d T_test = Eigen::Matrix4d::Identity();
          T_test.block<3, 3>(0, 0) = Rt;
          T_test.block<3, 1>(0, 3) = tt;
          Eigen::Matrix4d T_chk = T_test.inverse() * T_R_B_;
          double rot_jump = so3_log(T_pred.block<3, 3>(0, 0).transpose() * T_chk.block<3, 3>(0, 0)).norm();
          double trans_jump = (T_chk.block<3, 1>(0, 3) - T_pred.block<3, 1>(0, 3)).norm();
          plausible = rot_jump < max_rot_jump_ && trans_jump < max_trans_jump_;
          if (!plausible) ++rejected_;
        }
        if (plausible) {
          cv::Rodrigues(rvec, Rcw);
          Eigen::Matrix3d R_R_W;
          Eigen::Vector3d t_R_W;
          cv::cv2eigen(Rcw, R_R_W);
          cv::cv2eigen(tvec, t_R_W);
          Eigen::Matrix4d T_RW = Eigen::Matrix4d::Identity();
          T_RW.block<3, 3>(0, 0) = R_R_W;
          T_RW.block<3, 1>(0, 3) = t_R_W;
          Eigen::Matrix4d T_W_R_pnp = T_RW.inverse();
          Eigen::Matrix4d T_pnp = T_W_R_pnp * T_R_B_;
          // fuse the rotations: the gyroscope's prediction moved part of the way to PnP's
          Eigen::Matrix3d Rp = T_pred.block<3, 3>(0, 0), Rv = T_pnp.block<3, 3>(0, 0);
          Eigen::Matrix3d Rf = Rp * so3_exp((1.0 - gyro_weight_) * so3_log(Rp.transpose() * Rv));
          // keep the camera centre PnP found; the body follows the fused rotation
          Eigen::Vector3d c_W = T_W_R_pnp.block<3, 1>(0, 3);
          Eigen::Matrix3d R_W_R = Rf * T_B_R_.block<3, 3>(0, 0);
          T_new.block<3, 3>(0, 0) = Rf;
          T_new.block<3, 1>(0, 3) = c_W + R_W_R * T_R_B_.block<3, 1>(0, 3);
          inliers_ = (int)in.size();
          for (int k : in) {
            Landmark l = landmarks_[idx[(size_t)k]];
            l.px = cv::Point2f((float)img[(size_t)k].x, (float)img[(size_t)k].y);
            kept.push_back(l);
          }
          ok = true;
        }
      }
    }
    if (ok) {
      v_W_ = (T_new.block<3, 1>(0, 3) - T_W_B_.block<3, 1>(0, 3)) / dt;
      lost_frames_ = 0;
    } else {
      ++pnp_failures_;
      ++lost_frames_;
    }
    T_W_B_ = T_new;
    landmarks_ = kept;
  }

  void add_landmarks(const cv::Mat &L, const cv::Mat &R) {
    int want = max_features_ - (int)landmarks_.size();
    if (want < max_features_ / 4) return;
    cv::Mat mask(size_, CV_8UC1, cv::Scalar(255));
    for (const auto &l : landmarks_) cv::circle(mask, l.px, (int)min_distance_, cv::Scalar(0), -1);
    std::vector<cv::Point2f> corners;
    cv::goodFeaturesToTrack(L, corners, want, 0.01, min_distance_, mask, 3);
    if (corners.empty()) return;
    std::vector<cv::Point2f> right = corners;
    std::vector<uchar> st;
    std::vector<float> err;
    cv::calcOpticalFlowPyrLK(L, R, corners, right, st, err, cv::Size(21, 21), 3,
                             cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01),
                             cv::OPTFLOW_USE_INITIAL_FLOW);
    Eigen::Matrix4d T = T_W_R();
    for (size_t i = 0; i < corners.size(); ++i) {
      if (!st[i] || std::abs(right[i].y - corners[i].y) > 1.5) continue;
      double d = corners[i].x - right[i].x;
      if (std::abs(d) < 0.5) continue;
      double z = f_ * baseline_ / d;
      if (!(z > 0.2 && z < max_depth_)) continue;
      Eigen::Vector4d p(z * (corners[i].x - cx_) / f_, z * (corners[i].y - cy_) / f_, z, 1.0);
      landmarks_.push_back({corners[i], (T * p).head<3>()});
      ++added_;
    }
  }

  cv::Size size_;
  cv::Mat map0x_, map0y_, map1x_, map1y_, K_, prev_;
  double f_ = 0, cx_ = 0, cy_ = 0, baseline_ = 0;
  Eigen::Matrix4d T_B_R_, T_R_B_, T_W_B_ = Eigen::Matrix4d::Identity();
  Eigen::Vector3d v_W_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d dR_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d accel_sum_ = Eigen::Vector3d::Zero(), last_gyro_ = Eigen::Vector3d::Zero();
  int accel_n_ = 0;
  double last_imu_t_ = 0, prev_t_ = 0;
  bool have_imu_ = false, initialized_ = false;
  std::vector<Landmark> landmarks_;
  int max_features_ = 200, min_inliers_ = 12, max_lost_frames_ = 5;
  double min_distance_ = 20, ransac_px_ = 1.5, gyro_weight_ = 0.5, max_depth_ = 40;
  double max_rot_jump_ = 0.1, max_trans_jump_ = 0.5;
  int tracked_ = 0, inliers_ = 0, added_ = 0, lost_frames_ = 0, pnp_failures_ = 0, rejected_ = 0;
};

VIO_GYM_BRIDGE(_stereo_vo, StereoVO) { m.doc() = "stereo VO fused with the gyroscope (vio_gym's native plug-in example)"; }
