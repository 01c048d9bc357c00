/* A foreign ROS 2 participant for the SROS2 tests: Debian's Cyclone DDS 0.10 (libddsc0debian)
 * with its DDS Security plugins (PKI-DH, permissions, AES-GCM), given an SROS2 enclave
 * directory, or none (an unauthenticated participant).
 *
 *   peer [--enclave DIR] [--iface IF] [--domain N] MODE ARG SECONDS [VX]
 *     topics  -        SECONDS     the ROS topics (rt/...) it discovers
 *     listen  NS       SECONDS     /NS/pose: samples read, the last z, the age of each on
 *                                  arrival (now - header.stamp, same host) p50 and p90
 *     image   NS       SECONDS     /NS/image_raw (sensor-data QoS): pictures and MB received
 *                                  per second, and their ages on arrival (p50, p90)
 *     drive   NS       SECONDS VX  /NS/cmd_vel at 20 Hz (linear.x = VX), then a zero twist
 *     call    SERVICE  SECONDS     a std_srvs/Trigger call (/d1/takeoff, /all/emergency)
 *
 * Prints one JSON line. Entity creation that security refuses is reported, not fatal. */
#include <dds/dds.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "ros.h"

#define PLUGINS "/usr/lib/x86_64-linux-gnu/libddsc0debian/"

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + t.tv_nsec * 1e-9;
}

static double wall_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_REALTIME, &t);
  return t.tv_sec + t.tv_nsec * 1e-9;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static double pct(double *v, long n, double p) {
  if (n == 0) return -1;
  qsort(v, (size_t)n, sizeof *v, cmp_double);
  return v[(long)(p * (double)(n - 1) + 0.5)];
}

static dds_qos_t *ros_qos(void) {
  dds_qos_t *q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_MSECS(100));
  dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 10);
  dds_data_representation_id_t cdr = DDS_DATA_REPRESENTATION_XCDR1;
  dds_qset_data_representation(q, 1, &cdr);
  return q;
}

int main(int argc, char **argv) {
  const char *enclave = NULL, *iface = "lo";
  int domain = 0, i = 1;
  for (; i < argc && strncmp(argv[i], "--", 2) == 0; i += 2) {
    if (i + 1 >= argc) break;
    if (!strcmp(argv[i], "--enclave")) enclave = argv[i + 1];
    else if (!strcmp(argv[i], "--iface")) iface = argv[i + 1];
    else if (!strcmp(argv[i], "--domain")) domain = atoi(argv[i + 1]);
  }
  if (argc - i < 3) {
    fprintf(stderr, "usage: peer [--enclave DIR] [--iface IF] [--domain N] MODE ARG SECONDS [VX]\n");
    return 2;
  }
  const char *mode = argv[i], *arg = argv[i + 1];
  double seconds = atof(argv[i + 2]);
  double vx = argc - i > 3 ? atof(argv[i + 3]) : 0.0;

  char security[8192] = "";
  if (enclave) {
    snprintf(security, sizeof security,
             "<Security><Authentication>"
             "<Library path=\"" PLUGINS "libdds_security_auth.so\" initFunction=\"init_authentication\" finalizeFunction=\"finalize_authentication\"/>"
             "<IdentityCA>file:%s/identity_ca.cert.pem</IdentityCA>"
             "<IdentityCertificate>file:%s/cert.pem</IdentityCertificate>"
             "<PrivateKey>file:%s/key.pem</PrivateKey></Authentication>"
             "<AccessControl>"
             "<Library path=\"" PLUGINS "libdds_security_ac.so\" initFunction=\"init_access_control\" finalizeFunction=\"finalize_access_control\"/>"
             "<PermissionsCA>file:%s/permissions_ca.cert.pem</PermissionsCA>"
             "<Governance>file:%s/governance.p7s</Governance>"
             "<Permissions>file:%s/permissions.p7s</Permissions></AccessControl>"
             "<Cryptographic>"
             "<Library path=\"" PLUGINS "libdds_security_crypto.so\" initFunction=\"init_crypto\" finalizeFunction=\"finalize_crypto\"/>"
             "</Cryptographic></Security>",
             enclave, enclave, enclave, enclave, enclave, enclave);
  }
  /* PEER_TRACE=FILE: Cyclone's own trace, for when a handshake fails. */
  char trace[1024] = "";
  if (getenv("PEER_TRACE"))
    snprintf(trace, sizeof trace, "<Tracing><Verbosity>finest</Verbosity><OutputFile>%s</OutputFile></Tracing>", getenv("PEER_TRACE"));
  char config[12288];
  snprintf(config, sizeof config,
           "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"%s\" multicast=\"true\"/></Interfaces></General>%s%s</Domain></CycloneDDS>",
           iface, security, trace);
  dds_entity_t dom = dds_create_domain((dds_domainid_t)domain, config);
  if (dom < 0) {
    printf("{\"error\":\"domain: %s\"}\n", dds_strretcode(dom));
    return 1;
  }
  dds_entity_t dp = dds_create_participant((dds_domainid_t)domain, NULL, NULL);
  if (dp < 0) {
    printf("{\"error\":\"participant: %s\"}\n", dds_strretcode(dp));
    return 1;
  }
  dds_qos_t *qos = ros_qos();
  double end = now_s() + seconds;

  if (!strcmp(mode, "topics")) {
    dds_entity_t r = dds_create_reader(dp, DDS_BUILTIN_TOPIC_DCPSPUBLICATION, NULL, NULL);
    char names[64][128];
    int n = 0;
    while (now_s() < end) {
      void *buf[16] = {NULL};
      dds_sample_info_t info[16];
      int got = dds_take(r, buf, info, 16, 16);
      for (int k = 0; k < got; k++) {
        if (!info[k].valid_data) continue;
        dds_builtintopic_endpoint_t *e = buf[k];
        if (strncmp(e->topic_name, "rt/", 3) && strncmp(e->topic_name, "rq/", 3) && strncmp(e->topic_name, "rr/", 3)) continue;
        int seen = 0;
        for (int j = 0; j < n; j++) seen |= !strcmp(names[j], e->topic_name);
        if (!seen && n < 64) snprintf(names[n++], 128, "%s", e->topic_name);
      }
      if (got > 0) dds_return_loan(r, buf, got);
      dds_sleepfor(DDS_MSECS(50));
    }
    printf("{\"topics\":[");
    for (int j = 0; j < n; j++) printf("%s\"%s\"", j ? "," : "", names[j]);
    printf("]}\n");
  } else if (!strcmp(mode, "listen")) {
    char name[256];
    snprintf(name, sizeof name, "rt/%s/pose", arg);
    dds_entity_t t = dds_create_topic(dp, &geometry_msgs_msg_dds__PoseStamped__desc, name, qos, NULL);
    dds_entity_t r = t < 0 ? t : dds_create_reader(dp, t, qos, NULL);
    if (r < 0) {
      printf("{\"reader\":\"refused: %s\"}\n", dds_strretcode(r));
      return 0;
    }
    long count = 0, cap = 1 << 16;
    double z = 0, first = -1, *age_ms = malloc(sizeof(double) * (size_t)cap);
    /* A waitset, so each pose's arrival is timed when it comes, not at a polling tick. */
    dds_entity_t ws = dds_create_waitset(dp);
    dds_entity_t cond = dds_create_readcondition(r, DDS_ANY_STATE);
    dds_waitset_attach(ws, cond, 0);
    while (now_s() < end) {
      dds_waitset_wait(ws, NULL, 0, DDS_MSECS(100));
      void *buf[16] = {NULL};
      dds_sample_info_t info[16];
      int got = dds_take(r, buf, info, 16, 16);
      double at = wall_s();
      for (int k = 0; k < got; k++) {
        if (!info[k].valid_data) continue;
        geometry_msgs_msg_dds__PoseStamped_ *p = buf[k];
        if (first < 0) first = seconds - (end - now_s());
        z = p->pose.position.z;
        if (count < cap) age_ms[count] = (at - (p->header.stamp.sec + p->header.stamp.nanosec * 1e-9)) * 1e3;
        count++;
      }
      if (got > 0) dds_return_loan(r, buf, got);
    }
    long n = count < cap ? count : cap;
    double p90 = pct(age_ms, n, 0.9), p50 = pct(age_ms, n, 0.5);
    printf("{\"reader\":\"ok\",\"poses\":%ld,\"z\":%.4f,\"first_s\":%.3f,\"age_ms_p50\":%.3f,\"age_ms_p90\":%.3f}\n",
           count, z, first, p50, p90);
  } else if (!strcmp(mode, "image")) {
    char name[256];
    snprintf(name, sizeof name, "rt/%s/image_raw", arg);
    dds_qos_t *sensor = dds_create_qos();
    dds_qset_reliability(sensor, DDS_RELIABILITY_BEST_EFFORT, 0);
    dds_qset_history(sensor, DDS_HISTORY_KEEP_LAST, 5);
    dds_data_representation_id_t cdr = DDS_DATA_REPRESENTATION_XCDR1;
    dds_qset_data_representation(sensor, 1, &cdr);
    dds_entity_t t = dds_create_topic(dp, &sensor_msgs_msg_dds__Image__desc, name, sensor, NULL);
    dds_entity_t r = t < 0 ? t : dds_create_reader(dp, t, sensor, NULL);
    if (r < 0) {
      printf("{\"reader\":\"refused: %s\"}\n", dds_strretcode(r));
      return 0;
    }
    long pictures = 0, cap = 1 << 14;
    double bytes = 0, first = -1, last = 0, *age_ms = malloc(sizeof(double) * (size_t)cap);
    while (now_s() < end) {
      void *buf[4] = {NULL};
      dds_sample_info_t info[4];
      int got = dds_take(r, buf, info, 4, 4);
      for (int k = 0; k < got; k++) {
        if (!info[k].valid_data) continue;
        sensor_msgs_msg_dds__Image_ *im = buf[k];
        last = now_s();
        if (first < 0) first = last;
        else {
          if (pictures < cap) age_ms[pictures] = (wall_s() - (im->header.stamp.sec + im->header.stamp.nanosec * 1e-9)) * 1e3;
          pictures++;
          bytes += im->data._length;
        }
      }
      if (got > 0) dds_return_loan(r, buf, got);
      dds_sleepfor(DDS_MSECS(2));
    }
    double span = last - first;
    long n = pictures < cap ? pictures : cap;
    double p90 = pct(age_ms, n, 0.9), p50 = pct(age_ms, n, 0.5);
    printf("{\"reader\":\"ok\",\"pictures\":%ld,\"per_s\":%.2f,\"mb_s\":%.2f,\"age_ms_p50\":%.2f,\"age_ms_p90\":%.2f}\n",
           pictures, span > 0 ? pictures / span : 0, span > 0 ? bytes / span / 1e6 : 0, p50, p90);
  } else if (!strcmp(mode, "drive")) {
    char name[256];
    snprintf(name, sizeof name, "rt/%s/cmd_vel", arg);
    dds_entity_t t = dds_create_topic(dp, &geometry_msgs_msg_dds__Twist__desc, name, qos, NULL);
    dds_entity_t w = t < 0 ? t : dds_create_writer(dp, t, qos, NULL);
    if (w < 0) {
      printf("{\"writer\":\"refused: %s\"}\n", dds_strretcode(w));
      return 0;
    }
    geometry_msgs_msg_dds__Twist_ tw;
    memset(&tw, 0, sizeof tw);
    tw.linear.x = vx;
    long sent = 0;
    uint32_t matched = 0;
    while (now_s() < end) {
      dds_publication_matched_status_t st;
      if (dds_get_publication_matched_status(w, &st) == 0 && st.current_count > matched) matched = st.current_count;
      if (dds_write(w, &tw) == 0) sent++;
      dds_sleepfor(DDS_MSECS(50));
    }
    memset(&tw, 0, sizeof tw);
    dds_write(w, &tw);
    dds_sleepfor(DDS_MSECS(300));
    printf("{\"writer\":\"ok\",\"sent\":%ld,\"matched\":%u}\n", sent, matched);
  } else if (!strcmp(mode, "call")) {
    char rq[256], rr[256];
    snprintf(rq, sizeof rq, "rq%sRequest", arg);
    snprintf(rr, sizeof rr, "rr%sReply", arg);
    dds_entity_t tq = dds_create_topic(dp, &std_srvs_srv_dds__Trigger_Request__desc, rq, qos, NULL);
    dds_entity_t tr = dds_create_topic(dp, &std_srvs_srv_dds__Trigger_Response__desc, rr, qos, NULL);
    dds_entity_t w = tq < 0 ? tq : dds_create_writer(dp, tq, qos, NULL);
    dds_entity_t r = tr < 0 ? tr : dds_create_reader(dp, tr, qos, NULL);
    if (w < 0 || r < 0) {
      printf("{\"client\":\"refused: %s\"}\n", dds_strretcode(w < 0 ? w : r));
      return 0;
    }
    /* Wait for the server's request reader before calling, as rclcpp's wait_for_service. */
    uint32_t matched = 0;
    while (now_s() < end && matched == 0) {
      dds_publication_matched_status_t st;
      if (dds_get_publication_matched_status(w, &st) == 0) matched = st.current_count;
      dds_sleepfor(DDS_MSECS(50));
    }
    dds_sleepfor(DDS_MSECS(200));
    std_srvs_srv_dds__Trigger_Request_ req = {.client = 0x5eed5eedULL, .seq = 1, .structure_needs_at_least_one_member = 0};
    if (matched) dds_write(w, &req);
    int answered = 0, success = 0;
    char message[256] = "";
    while (matched && now_s() < end && !answered) {
      void *buf[4] = {NULL};
      dds_sample_info_t info[4];
      int got = dds_take(r, buf, info, 4, 4);
      for (int k = 0; k < got; k++) {
        std_srvs_srv_dds__Trigger_Response_ *p = buf[k];
        if (!info[k].valid_data || p->client != req.client || p->seq != req.seq) continue;
        answered = 1;
        success = p->success;
        snprintf(message, sizeof message, "%s", p->message ? p->message : "");
        for (char *c = message; *c; c++)
          if (*c == '"' || *c == '\\') *c = '\'';
      }
      if (got > 0) dds_return_loan(r, buf, got);
      dds_sleepfor(DDS_MSECS(20));
    }
    printf("{\"client\":\"ok\",\"matched\":%u,\"answered\":%s,\"success\":%s,\"message\":\"%s\"}\n", matched,
           answered ? "true" : "false", success ? "true" : "false", message);
  } else {
    fprintf(stderr, "unknown mode %s\n", mode);
    return 2;
  }
  fflush(stdout);
  dds_delete_qos(qos);
  dds_delete(dp);
  dds_delete(dom);
  return 0;
}
