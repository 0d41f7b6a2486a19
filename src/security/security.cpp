#include "fdpe/security/security.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/pkcs7.h>
#include <openssl/rand.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "fdpe/problem/scenario.hpp"

namespace fdpe::security {

namespace fs = std::filesystem;

namespace {

constexpr const char* kOrganisation = "FDPE";
constexpr long kCaDays = 3650;
constexpr long kClockSkewSeconds = 3600;  // certificates start an hour early: clocks a little behind
constexpr long kSecondsPerDay = 86400;
constexpr long kTimeZoneSlackSeconds = 14 * 3600;  // UTC-12 .. UTC+14

// The topics (src/dds/qos.cpp names them; a test checks the governance covers each).
constexpr const char* kCombine = "fdpe_combine";
constexpr const char* kTrajectory = "fdpe_trajectory";
constexpr const char* kStatus = "fdpe_status";
constexpr const char* kReference = "fdpe_reference";
constexpr const char* kVectors = "fdpe_vectors";  // dds.combine_protocol: lockstep

template <class T, void (*F)(T*)>
struct Deleter {
  void operator()(T* p) const { F(p); }
};
using Bio = std::unique_ptr<BIO, Deleter<BIO, BIO_free_all>>;
using Key = std::unique_ptr<EVP_PKEY, Deleter<EVP_PKEY, EVP_PKEY_free>>;
using Cert = std::unique_ptr<X509, Deleter<X509, X509_free>>;
using Store = std::unique_ptr<X509_STORE, Deleter<X509_STORE, X509_STORE_free>>;
using StoreCtx = std::unique_ptr<X509_STORE_CTX, Deleter<X509_STORE_CTX, X509_STORE_CTX_free>>;
using Pkcs7 = std::unique_ptr<PKCS7, Deleter<PKCS7, PKCS7_free>>;

/// The newest OpenSSL error as text ("" if none), clearing the queue.
std::string ssl_error() {
  std::string out;
  unsigned long e = 0;
  while ((e = ERR_get_error()) != 0) {
    char buf[256];
    ERR_error_string_n(e, buf, sizeof buf);
    out = buf;
  }
  return out;
}

[[noreturn]] void fail(const std::string& what) {
  const std::string ssl = ssl_error();
  throw std::runtime_error(what + (ssl.empty() ? "" : " (" + ssl + ")"));
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw std::runtime_error(p.string() + ": cannot read (" + std::strerror(errno) + ")");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Writes `text` to `p` with `mode` (replacing the file, also its mode).
void write_file(const fs::path& p, const std::string& text, mode_t mode) {
  const fs::path tmp = p.string() + ".tmp";
  ::unlink(tmp.c_str());  // a leftover of an interrupted run; never follow a planted link
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, mode);
  if (fd < 0) throw std::runtime_error(tmp.string() + ": cannot create (" + std::strerror(errno) + ")");
  bool ok = ::fchmod(fd, mode) == 0;
  std::size_t off = 0;
  while (ok && off < text.size()) {
    const ssize_t n = ::write(fd, text.data() + off, text.size() - off);
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) off += static_cast<std::size_t>(n);
  }
  ok = ::fsync(fd) == 0 && ok;
  ok = ::close(fd) == 0 && ok;
  if (!ok || ::rename(tmp.c_str(), p.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    ::unlink(tmp.c_str());
    throw std::runtime_error(p.string() + ": cannot write (" + err + ")");
  }
}

/// Creates `d` with `mode`; an existing folder keeps its mode (its owner may have made it
/// stricter), except that `strict` folders (the CA keys') lose any group/other access.
void make_dir(const fs::path& d, mode_t mode, bool strict = false) {
  std::error_code ec;
  const bool existed = fs::exists(d, ec);
  fs::create_directories(d, ec);
  if (ec) throw std::runtime_error(d.string() + ": cannot create folder (" + ec.message() + ")");
  struct stat st {};
  if (::stat(d.c_str(), &st) != 0) throw std::runtime_error(d.string() + ": cannot stat (" + std::strerror(errno) + ")");
  const mode_t want = existed ? (strict ? (st.st_mode & 0700) : (st.st_mode & 07777)) : mode;
  if ((st.st_mode & 07777) != want && ::chmod(d.c_str(), want) != 0)
    throw std::runtime_error(d.string() + ": cannot chmod (" + std::strerror(errno) + ")");
}

std::string bio_text(BIO* b) {
  char* data = nullptr;
  const long n = BIO_get_mem_data(b, &data);
  return std::string(data, static_cast<std::size_t>(n));
}

Bio mem_bio(const std::string& text) {
  Bio b(BIO_new_mem_buf(text.data(), static_cast<int>(text.size())));
  if (!b) fail("out of memory");
  return b;
}

Key new_p256_key() {
  Key k(EVP_EC_gen("P-256"));
  if (!k) fail("cannot generate an ECDSA P-256 key");
  return k;
}

/// PEM (PKCS#8) of `k`, encrypted with AES-256-CBC under `passphrase` unless it is empty.
std::string key_pem(EVP_PKEY* k, const std::string& passphrase = {}) {
  Bio b(BIO_new(BIO_s_mem()));
  const EVP_CIPHER* cipher = passphrase.empty() ? nullptr : EVP_aes_256_cbc();
  auto* pass = passphrase.empty() ? nullptr : reinterpret_cast<unsigned char*>(const_cast<char*>(passphrase.data()));
  if (!b || PEM_write_bio_PrivateKey(b.get(), k, cipher, pass, static_cast<int>(passphrase.size()), nullptr, nullptr) != 1)
    fail("cannot encode a key");
  return bio_text(b.get());
}

std::string cert_pem(X509* c) {
  Bio b(BIO_new(BIO_s_mem()));
  if (!b || PEM_write_bio_X509(b.get(), c) != 1) fail("cannot encode a certificate");
  return bio_text(b.get());
}

Cert load_cert(const fs::path& p) {
  const std::string text = read_file(p);
  Bio b = mem_bio(text);
  Cert c(PEM_read_bio_X509(b.get(), nullptr, nullptr, nullptr));
  if (!c) fail(p.string() + ": not a PEM certificate");
  return c;
}

/// The key in `p`, decrypted with `passphrase` when it is encrypted. Never prompts.
Key load_key(const fs::path& p, const std::string* passphrase = nullptr, const std::string& passphrase_from = {}) {
  const std::string text = read_file(p);
  const bool encrypted = text.find("-----BEGIN ENCRYPTED PRIVATE KEY-----") != std::string::npos ||
                         text.find("Proc-Type: 4,ENCRYPTED") != std::string::npos;
  if (encrypted && passphrase == nullptr)
    throw std::runtime_error(p.string() + ": the key is encrypted and no passphrase was given (systemd: "
                             "LoadCredential=fdpe-key-passphrase:FILE; otherwise $FDPE_KEY_PASSPHRASE_FILE; docs/security.md)");
  Bio b = mem_bio(text);
  auto cb = [](char* buf, int size, int, void* u) -> int {
    const auto* pw = static_cast<const std::string*>(u);
    if (pw == nullptr || static_cast<int>(pw->size()) > size) return -1;
    std::memcpy(buf, pw->data(), pw->size());
    return static_cast<int>(pw->size());
  };
  Key k(PEM_read_bio_PrivateKey(b.get(), nullptr, cb, const_cast<std::string*>(passphrase)));
  if (!k && encrypted) {
    ssl_error();  // the queue holds OpenSSL's "bad decrypt"
    throw std::runtime_error(p.string() + ": cannot decrypt the key with the passphrase of " + passphrase_from);
  }
  if (!k) fail(p.string() + ": not a PEM private key");
  return k;
}

X509_NAME* make_name(const std::string& cn) {
  X509_NAME* n = X509_NAME_new();
  if (n == nullptr ||
      X509_NAME_add_entry_by_txt(n, "O", MBSTRING_UTF8, reinterpret_cast<const unsigned char*>(kOrganisation), -1, -1, 0) != 1 ||
      X509_NAME_add_entry_by_txt(n, "CN", MBSTRING_UTF8, reinterpret_cast<const unsigned char*>(cn.c_str()), -1, -1, 0) != 1) {
    X509_NAME_free(n);
    fail("cannot build the subject of " + cn);
  }
  return n;
}

void add_ext(X509* c, X509* issuer, int nid, const char* value) {
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, issuer, c, nullptr, nullptr, 0);
  X509_EXTENSION* e = X509V3_EXT_conf_nid(nullptr, &ctx, nid, value);
  if (e == nullptr || X509_add_ext(c, e, -1) != 1) {
    X509_EXTENSION_free(e);
    fail(std::string("cannot add the certificate extension ") + value);
  }
  X509_EXTENSION_free(e);
}

/// A certificate for `key` named `cn`, valid [from, from + days), signed by (issuer, issuer_key),
/// or self-signed when issuer is null.
Cert issue(EVP_PKEY* key, const std::string& cn, bool ca, std::time_t from, long days, X509* issuer, EVP_PKEY* issuer_key) {
  Cert c(X509_new());
  if (!c || X509_set_version(c.get(), 2) != 1) fail("cannot create a certificate");
  unsigned char serial[16];
  if (RAND_bytes(serial, sizeof serial) != 1) fail("no random bytes for a serial number");
  serial[0] &= 0x7f;  // positive
  BIGNUM* bn = BN_bin2bn(serial, sizeof serial, nullptr);
  ASN1_INTEGER* sn = bn ? BN_to_ASN1_INTEGER(bn, nullptr) : nullptr;
  BN_free(bn);
  if (sn == nullptr || X509_set_serialNumber(c.get(), sn) != 1) {
    ASN1_INTEGER_free(sn);
    fail("cannot set a serial number");
  }
  ASN1_INTEGER_free(sn);
  X509_NAME* name = make_name(cn);
  const int ok_subject = X509_set_subject_name(c.get(), name);
  const int ok_issuer = X509_set_issuer_name(c.get(), issuer ? X509_get_subject_name(issuer) : name);
  X509_NAME_free(name);
  if (ok_subject != 1 || ok_issuer != 1) fail("cannot name the certificate of " + cn);
  if (ASN1_TIME_set(X509_getm_notBefore(c.get()), from) == nullptr ||
      ASN1_TIME_set(X509_getm_notAfter(c.get()), from + days * kSecondsPerDay) == nullptr)
    fail("cannot set the validity of " + cn);
  if (X509_set_pubkey(c.get(), key) != 1) fail("cannot set the key of " + cn);
  X509* iss = issuer ? issuer : c.get();
  add_ext(c.get(), iss, NID_basic_constraints, ca ? "critical,CA:TRUE" : "critical,CA:FALSE");
  add_ext(c.get(), iss, NID_key_usage, ca ? "critical,digitalSignature,keyCertSign,cRLSign" : "critical,digitalSignature,keyAgreement");
  add_ext(c.get(), iss, NID_subject_key_identifier, "hash");
  if (X509_sign(c.get(), issuer_key ? issuer_key : key, EVP_sha256()) <= 0) fail("cannot sign the certificate of " + cn);
  return c;
}

/// S/MIME (clear-signed, text) of `doc` by (signer, key), as `openssl smime -sign -text`.
std::string smime_sign(const std::string& doc, X509* signer, EVP_PKEY* key) {
  const int flags = PKCS7_DETACHED | PKCS7_TEXT;
  Bio in = mem_bio(doc);
  Pkcs7 p7(PKCS7_sign(signer, key, nullptr, in.get(), flags));
  if (!p7) fail("cannot sign a document");
  Bio again = mem_bio(doc);
  Bio out(BIO_new(BIO_s_mem()));
  if (!out || SMIME_write_PKCS7(out.get(), p7.get(), again.get(), flags) != 1) fail("cannot write an S/MIME document");
  return bio_text(out.get());
}

/// Verifies an S/MIME document against `ca` the way Fast DDS does (PKCS7_TEXT); returns the
/// signed content.
std::string smime_verify(const fs::path& file, X509* ca, const fs::path& ca_file) {
  const std::string text = read_file(file);
  Bio in = mem_bio(text);
  BIO* content = nullptr;
  Pkcs7 p7(SMIME_read_PKCS7(in.get(), &content));
  Bio content_owner(content);
  if (!p7) fail(file.string() + ": not an S/MIME signed document");
  Store store(X509_STORE_new());
  if (!store || X509_STORE_add_cert(store.get(), ca) != 1) fail("cannot build a certificate store");
  Bio out(BIO_new(BIO_s_mem()));
  if (PKCS7_verify(p7.get(), nullptr, store.get(), content, out.get(), PKCS7_TEXT) != 1)
    fail(file.string() + ": its signature does not verify against the permissions CA " + ca_file.string() +
         " (signed by another CA, or altered)");
  return bio_text(out.get());
}

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}

/// xs:dateTime without zone, UTC, as Fast DDS's permissions parser reads it.
std::string xml_time(std::time_t t) {
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  return buf;
}

struct Rule {
  std::vector<std::string> topics;
  std::vector<std::string> partitions;  // empty: the default partition
};

std::string criteria(const char* tag, const std::vector<Rule>& rules) {
  std::string o;
  for (const auto& r : rules) {
    o += std::string("        <") + tag + ">\n          <topics>\n";
    for (const auto& t : r.topics) o += "            <topic>" + t + "</topic>\n";
    o += "          </topics>\n";
    if (!r.partitions.empty()) {
      o += "          <partitions>\n";
      for (const auto& p : r.partitions) o += "            <partition>" + xml_escape(p) + "</partition>\n";
      o += "          </partitions>\n";
    }
    o += std::string("        </") + tag + ">\n";
  }
  return o;
}

std::string partition_of(int k) { return "agent." + std::to_string(k); }

std::time_t asn1_to_time(const ASN1_TIME* a) {
  std::tm tm{};
  if (ASN1_TIME_to_tm(a, &tm) != 1) return 0;
  return timegm(&tm);
}

}  // namespace

std::string agent_identity(int k) { return "agent-" + std::to_string(k); }

std::vector<std::string> identities(const config::Config& cfg) {
  std::vector<std::string> out;
  for (int k = 0; k < cfg.swarm.agents; ++k) out.push_back(agent_identity(k));
  out.emplace_back(kDatagenIdentity);
  out.emplace_back(kMonitorIdentity);
  return out;
}

std::string subject_rfc2253(const std::string& identity) { return "CN=" + identity + ",O=" + kOrganisation; }

Files files_of(const fs::path& dir, const std::string& identity) {
  Files f;
  f.identity_ca = dir / "identity_ca.pem";
  f.permissions_ca = dir / "permissions_ca.pem";
  f.governance = dir / "governance.p7s";
  f.certificate = dir / identity / "cert.pem";
  f.private_key = dir / identity / "key.pem";
  f.permissions = dir / identity / "permissions.p7s";
  f.crl = dir / "identity_crl.pem";
  return f;
}

std::string governance_xml(const config::Config& cfg) {
  std::string topics;
  for (const char* t : {kCombine, kVectors, kTrajectory, kStatus, kReference})
    topics += std::string("        <topic_rule>\n") +                                              //
              "          <topic_expression>" + t + "</topic_expression>\n" +                     //
              "          <enable_discovery_protection>true</enable_discovery_protection>\n" +    //
              "          <enable_liveliness_protection>true</enable_liveliness_protection>\n" +  //
              "          <enable_read_access_control>true</enable_read_access_control>\n" +      //
              "          <enable_write_access_control>true</enable_write_access_control>\n" +    //
              "          <metadata_protection_kind>SIGN_WITH_ORIGIN_AUTHENTICATION</metadata_protection_kind>\n" +
              "          <data_protection_kind>ENCRYPT</data_protection_kind>\n" +  //
              "        </topic_rule>\n";
  return std::string("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n") +
         "<!-- FDPE governance for run " + xml_escape(cfg.swarm.run_id) + ", written by fdpe-swarm certs (docs/security.md). -->\n" +
         "<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\">\n"
         "  <domain_access_rules>\n"
         "    <domain_rule>\n"
         "      <domains>\n"
         "        <id>" + std::to_string(cfg.dds.domain) + "</id>\n"
         "      </domains>\n"
         "      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>\n"
         "      <enable_join_access_control>true</enable_join_access_control>\n"
         "      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>\n"
         "      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>\n"
         "      <rtps_protection_kind>NONE</rtps_protection_kind>\n"
         "      <topic_access_rules>\n" +
         topics +
         "      </topic_access_rules>\n"
         "    </domain_rule>\n"
         "  </domain_access_rules>\n"
         "</dds>\n";
}

std::string permissions_xml(const config::Config& cfg, const std::string& identity, const std::vector<int>& neighbours,
                            std::time_t not_before, std::time_t not_after) {
  std::vector<Rule> pub, sub;
  const std::string statuses = "agent.*";
  if (identity == kDatagenIdentity) {
    pub.push_back({{kTrajectory, kReference}, {}});
    sub.push_back({{kStatus}, {statuses}});
  } else if (identity == kMonitorIdentity) {
    sub.push_back({{kStatus}, {statuses}});
    sub.push_back({{kReference}, {}});
  } else {
    int k = -1;
    for (int i = 0; i < cfg.swarm.agents && k < 0; ++i)
      if (identity == agent_identity(i)) k = i;
    if (k < 0) throw core::InvalidArgument("no identity '" + identity + "' in a swarm of " + std::to_string(cfg.swarm.agents) +
                                           " agents (agent-0 .. agent-" + std::to_string(cfg.swarm.agents - 1) +
                                           ", datagen, monitor)");
    pub.push_back({{kCombine, kVectors, kStatus}, {partition_of(k)}});
    std::vector<std::string> from;
    for (int n : neighbours) from.push_back(partition_of(n));
    if (!from.empty()) sub.push_back({{kCombine, kVectors}, from});
    sub.push_back({{kTrajectory, kReference}, {}});
  }
  return std::string("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n") +
         "<!-- FDPE permissions of " + identity + " in run " + xml_escape(cfg.swarm.run_id) +
         ", written by fdpe-swarm certs (docs/security.md). -->\n"
         "<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\">\n"
         "  <permissions>\n"
         "    <grant name=\"" + identity + "\">\n"
         "      <subject_name>" + subject_rfc2253(identity) + "</subject_name>\n"
         "      <validity>\n"
         "        <not_before>" + xml_time(not_before) + "</not_before>\n"
         "        <not_after>" + xml_time(not_after) + "</not_after>\n"
         "      </validity>\n"
         "      <allow_rule>\n"
         "        <domains>\n"
         "          <id>" + std::to_string(cfg.dds.domain) + "</id>\n"
         "        </domains>\n" +
         criteria("publish", pub) + criteria("subscribe", sub) +
         "      </allow_rule>\n"
         "      <default>DENY</default>\n"
         "    </grant>\n"
         "  </permissions>\n"
         "</dds>\n";
}

fs::path passphrase_file_from_environment() {
  if (const char* f = std::getenv("FDPE_KEY_PASSPHRASE_FILE"); f != nullptr && *f != '\0') return f;
  if (const char* d = std::getenv("CREDENTIALS_DIRECTORY"); d != nullptr && *d != '\0') {
    const fs::path p = fs::path(d) / "fdpe-key-passphrase";
    std::error_code ec;
    if (fs::exists(p, ec)) return p;
  }
  return {};
}

fs::path key_credential_from_environment() {
  if (const char* d = std::getenv("CREDENTIALS_DIRECTORY"); d != nullptr && *d != '\0') {
    const fs::path p = fs::path(d) / "fdpe-key";
    std::error_code ec;
    if (fs::exists(p, ec)) return p;
  }
  return {};
}

fs::path default_ca_dir(const fs::path& dir) {
  const fs::path d = dir.lexically_normal();
  const fs::path base = d.filename().empty() ? d.parent_path() : d;
  return base.parent_path() / (base.filename().string() + "-ca");
}

namespace {

/// The serial number of `c` in upper-case hex.
std::string serial_hex(X509* c) {
  BIGNUM* bn = ASN1_INTEGER_to_BN(X509_get0_serialNumber(c), nullptr);
  char* hex = bn ? BN_bn2hex(bn) : nullptr;
  BN_free(bn);
  if (hex == nullptr) fail("cannot read a serial number");
  std::string out(hex);
  OPENSSL_free(hex);
  return out;
}

/// One line of the offline CA folder's issued.tsv or revoked.tsv: serial, identity, time.
struct Record {
  std::string serial, identity, when;
};
std::vector<Record> read_records(const fs::path& p) {
  std::vector<Record> out;
  std::error_code ec;
  if (!fs::exists(p, ec)) return out;
  std::istringstream in(read_file(p));
  int line = 0;
  for (std::string l; std::getline(in, l);) {
    ++line;
    if (l.empty() || l[0] == '#') continue;
    std::istringstream f(l);
    Record r;
    if (!std::getline(f, r.serial, '\t') || !std::getline(f, r.identity, '\t') || !std::getline(f, r.when) ||
        r.serial.find_first_not_of("0123456789ABCDEF") != std::string::npos)
      throw std::runtime_error(p.string() + ":" + std::to_string(line) + ": not a line `SERIAL<tab>IDENTITY<tab>TIME`");
    out.push_back(r);
  }
  return out;
}
std::string records_text(const char* header, const std::vector<Record>& rs) {
  std::string out = std::string("# ") + header + "\n";
  for (const auto& r : rs) out += r.serial + "\t" + r.identity + "\t" + r.when + "\n";
  return out;
}

using Crl = std::unique_ptr<X509_CRL, Deleter<X509_CRL, X509_CRL_free>>;

/// The identity CA's CRL of `revoked`, valid [now - skew, now + days).
std::string crl_pem(const std::vector<Record>& revoked, X509* ca, EVP_PKEY* ca_key, std::time_t now, long days) {
  Crl crl(X509_CRL_new());
  if (!crl || X509_CRL_set_version(crl.get(), 1) != 1 || X509_CRL_set_issuer_name(crl.get(), X509_get_subject_name(ca)) != 1)
    fail("cannot create a CRL");
  auto set_time = [&](int (*setter)(X509_CRL*, const ASN1_TIME*), std::time_t t) {
    ASN1_TIME* a = ASN1_TIME_set(nullptr, t);
    const int ok = a ? setter(crl.get(), a) : 0;
    ASN1_TIME_free(a);
    if (ok != 1) fail("cannot set the CRL's validity");
  };
  set_time(X509_CRL_set1_lastUpdate, now - kClockSkewSeconds);
  set_time(X509_CRL_set1_nextUpdate, now + days * kSecondsPerDay);
  for (const auto& r : revoked) {
    BIGNUM* bn = nullptr;
    if (BN_hex2bn(&bn, r.serial.c_str()) == 0) fail("cannot read the serial " + r.serial);
    ASN1_INTEGER* sn = BN_to_ASN1_INTEGER(bn, nullptr);
    BN_free(bn);
    std::tm tm{};
    const std::time_t when = strptime(r.when.c_str(), "%Y-%m-%dT%H:%M:%SZ", &tm) ? timegm(&tm) : now;
    ASN1_TIME* at = ASN1_TIME_set(nullptr, when);
    X509_REVOKED* rev = X509_REVOKED_new();
    const bool ok = sn && at && rev && X509_REVOKED_set_serialNumber(rev, sn) == 1 && X509_REVOKED_set_revocationDate(rev, at) == 1 &&
                    X509_CRL_add0_revoked(crl.get(), rev) == 1;
    ASN1_INTEGER_free(sn);
    ASN1_TIME_free(at);
    if (!ok) {
      X509_REVOKED_free(rev);
      fail("cannot add " + r.serial + " to the CRL");
    }
  }
  if (X509_CRL_sort(crl.get()) != 1 || X509_CRL_sign(crl.get(), ca_key, EVP_sha256()) <= 0) fail("cannot sign the CRL");
  Bio b(BIO_new(BIO_s_mem()));
  if (!b || PEM_write_bio_X509_CRL(b.get(), crl.get()) != 1) fail("cannot encode the CRL");
  return bio_text(b.get());
}

/// The two CAs and their keys.
struct Cas {
  Cert id, perm;
  Key id_key, perm_key;
};

/// The CAs of `dir` (certificates) and `ca_dir` (keys), or new ones when neither holds any and
/// `may_create`. Refuses a partial set, and keys that are not the certificates'.
Cas load_or_create_cas(const fs::path& dir, const fs::path& ca_dir, bool may_create, std::time_t now, GenerateReport& rep) {
  const fs::path ica = dir / "identity_ca.pem", pca = dir / "permissions_ca.pem";
  const fs::path ica_key = ca_dir / "identity_ca.key.pem", pca_key = ca_dir / "permissions_ca.key.pem";
  auto put = [&](const fs::path& p, const std::string& text, mode_t mode) {
    write_file(p, text, mode);
    rep.written.push_back(p);
  };
  std::error_code ec;
  int present = 0;
  std::string missing;
  for (const fs::path* f : {&ica, &ica_key, &pca, &pca_key}) {
    if (fs::exists(*f, ec))
      ++present;
    else
      missing += (missing.empty() ? "" : ", ") + f->string();
  }
  if (present != 0 && present != 4)
    throw std::runtime_error(dir.string() + " and its offline CA folder " + ca_dir.string() + " hold only part of the CAs (missing " +
                             missing + "): bring the offline CA folder back (--ca DIR) to issue with it; new CAs would "
                             "orphan every deployed identity, so none are made over old ones");
  Cas c;
  if (present == 4) {
    c.id = load_cert(ica);
    c.id_key = load_key(ica_key);
    c.perm = load_cert(pca);
    c.perm_key = load_key(pca_key);
    if (X509_check_private_key(c.id.get(), c.id_key.get()) != 1 || X509_check_private_key(c.perm.get(), c.perm_key.get()) != 1)
      throw std::runtime_error(ca_dir.string() + ": its CA keys are not the keys of the CAs in " + dir.string() +
                               " (the offline folder of another swarm?)");
    return c;
  }
  if (!may_create)
    throw std::runtime_error(dir.string() + " holds no CAs (identity_ca.pem, permissions_ca.pem, and their keys in " +
                             ca_dir.string() + "): issue every identity first, without --only, --revoke or --renew-crl");
  rep.created_cas = true;
  c.id_key = new_p256_key();
  c.id = issue(c.id_key.get(), "FDPE identity CA", true, now - kClockSkewSeconds, kCaDays, nullptr, nullptr);
  c.perm_key = new_p256_key();
  c.perm = issue(c.perm_key.get(), "FDPE permissions CA", true, now - kClockSkewSeconds, kCaDays, nullptr, nullptr);
  put(ica_key, key_pem(c.id_key.get()), 0600);
  put(pca_key, key_pem(c.perm_key.get()), 0600);
  put(ica, cert_pem(c.id.get()), 0644);
  put(pca, cert_pem(c.perm.get()), 0644);
  return c;
}

}  // namespace

GenerateReport generate(const config::Config& cfg, const fs::path& dir, const GenerateOptions& opts) {
  if (opts.days < 1) throw core::InvalidArgument("certificates must be valid for at least 1 day (got " + std::to_string(opts.days) + ")");
  if (opts.crl_days < 1) throw core::InvalidArgument("the CRL must be valid for at least 1 day (got " + std::to_string(opts.crl_days) + ")");
  const std::vector<std::string> all = identities(cfg);
  const bool issuing = opts.revoke.empty() && !opts.renew_crl;
  if (!issuing && !opts.only.empty()) throw core::InvalidArgument("--only issues certificates; --revoke and --renew-crl issue none");
  std::vector<std::string> issue_for = !issuing ? std::vector<std::string>{} : opts.only.empty() ? all : opts.only;
  for (const auto* list : std::initializer_list<const std::vector<std::string>*>{&issue_for, &opts.revoke})
    for (const auto& id : *list)
      if (std::find(all.begin(), all.end(), id) == all.end())
        throw core::InvalidArgument("no identity '" + id + "' in this swarm (agent-0 .. agent-" +
                                    std::to_string(cfg.swarm.agents - 1) + ", datagen, monitor)");
  const fs::path ca_dir = opts.ca_dir.empty() ? default_ca_dir(dir) : opts.ca_dir;
  std::error_code ec;
  if (fs::exists(dir / "private", ec))
    throw std::runtime_error(dir.string() + "/private holds CA keys inside the deployed folder (the layout before the "
                             "offline CA): move them out with `mv " + (dir / "private").string() + "/*.key.pem " +
                             ca_dir.string() + "/ && rmdir " + (dir / "private").string() + "` (mkdir -m 700 " +
                             ca_dir.string() + " first), then run again");
  const problem::Network net = problem::build_network(cfg);
  const std::time_t now = std::time(nullptr);
  const std::time_t from = opts.not_before != 0 ? opts.not_before : now - kClockSkewSeconds;
  std::time_t until = from + opts.days * kSecondsPerDay;

  GenerateReport rep;
  rep.ca_dir = ca_dir;
  make_dir(dir, 0755);
  make_dir(ca_dir, 0700, true);
  const fs::path issued_file = ca_dir / "issued.tsv", revoked_file = ca_dir / "revoked.tsv";
  auto put = [&](const fs::path& p, const std::string& text, mode_t mode) {
    write_file(p, text, mode);
    rep.written.push_back(p);
  };
  const Cas cas = load_or_create_cas(dir, ca_dir, issuing && opts.only.empty(), now, rep);
  const Cert& id_ca = cas.id;
  const Cert& perm_ca = cas.perm;
  const Key& id_ca_key = cas.id_key;
  const Key& perm_ca_key = cas.perm_key;
  std::vector<Record> issued = read_records(issued_file);
  std::vector<Record> revoked = read_records(revoked_file);
  if (issuing) {
    // No identity outlives its CA.
    until = std::min(until, asn1_to_time(X509_get0_notAfter(id_ca.get())));
    const std::string gov = governance_xml(cfg);
    put(dir / "governance.xml", gov, 0644);
    put(dir / "governance.p7s", smime_sign(gov, perm_ca.get(), perm_ca_key.get()), 0644);
  }
  for (const auto& id : issue_for) {
    const Files f = files_of(dir, id);
    make_dir(f.certificate.parent_path(), 0755);
    Key key = new_p256_key();
    Cert cert = issue(key.get(), id, false, from, (until - from) / kSecondsPerDay, id_ca.get(), id_ca_key.get());
    std::vector<int> neighbours;
    for (int k = 0; k < cfg.swarm.agents; ++k)
      if (id == agent_identity(k)) neighbours = net.graph.neighbours[static_cast<std::size_t>(k)];
    // Fast DDS 2.9.1 reads the permissions' validity as local time (mktime) while we write UTC:
    // the window is widened by the largest time-zone offset so that no host sees it shifted
    // inside the certificate's, which stays exact.
    const std::string perm = permissions_xml(cfg, id, neighbours, from - kTimeZoneSlackSeconds, until + kTimeZoneSlackSeconds);
    put(f.private_key, key_pem(key.get(), opts.passphrase), 0600);
    put(f.certificate, cert_pem(cert.get()), 0644);
    put(f.permissions.parent_path() / "permissions.xml", perm, 0644);
    put(f.permissions, smime_sign(perm, perm_ca.get(), perm_ca_key.get()), 0644);
    issued.push_back({serial_hex(cert.get()), id, format_utc(now)});
  }
  // Revocation: every certificate ever issued to the identity (renewals included), and the one
  // deployed now (folders issued before issued.tsv existed).
  for (const auto& id : opts.revoke) {
    std::vector<std::string> serials;
    for (const auto& r : issued)
      if (r.identity == id) serials.push_back(r.serial);
    if (fs::exists(files_of(dir, id).certificate, ec)) serials.push_back(serial_hex(load_cert(files_of(dir, id).certificate).get()));
    if (serials.empty()) throw std::runtime_error("no certificate of " + id + " is known in " + issued_file.string() + " or " + dir.string());
    for (const auto& sn : serials)
      if (std::none_of(revoked.begin(), revoked.end(), [&](const Record& r) { return r.serial == sn; }))
        revoked.push_back({sn, id, format_utc(now)});
    rep.revoked.push_back(id);
  }
  if (!issue_for.empty()) put(issued_file, records_text("certificates issued by this CA: serial, identity, time", issued), 0600);
  if (!opts.revoke.empty()) put(revoked_file, records_text("revoked certificates: serial, identity, time", revoked), 0600);
  if (opts.renew_crl && revoked.empty())
    throw std::runtime_error(revoked_file.string() + " lists no revoked certificate: there is no CRL to renew");
  // The CRL is re-signed by every run once something is revoked: its nextUpdate moves on.
  if (!revoked.empty()) {
    put(dir / "identity_crl.pem", crl_pem(revoked, id_ca.get(), id_ca_key.get(), now, opts.crl_days), 0644);
    rep.crl_next_update = now + opts.crl_days * kSecondsPerDay;
  }
  return rep;
}

std::string format_utc(std::time_t t) { return xml_time(t) + "Z"; }


namespace {
Checked check_files(const Files& f, std::time_t now, int domain);
}

Checked check_participant(const Files& f, std::time_t now, int domain) {
  try {
    return check_files(f, now, domain);
  } catch (const CredentialsError&) {
    throw;
  } catch (const std::runtime_error& e) {
    throw CredentialsError(e.what());
  }
}

namespace {
/// The identity CRL next to the CAs: signed by the identity CA, current at `now`, and not listing
/// `cert`. Fast DDS checks every remote certificate against it (X509_V_FLAG_CRL_CHECK), so an
/// expired CRL would fail every handshake: refused here with the file named.
void check_crl(const Files& f, X509* ca, X509* cert, std::time_t now, Checked& out) {
  const std::string text = read_file(f.crl);
  Bio b = mem_bio(text);
  Crl crl(PEM_read_bio_X509_CRL(b.get(), nullptr, nullptr, nullptr));
  if (!crl) fail(f.crl.string() + ": not a PEM CRL");
  if (X509_CRL_verify(crl.get(), X509_get0_pubkey(ca)) != 1)
    fail(f.crl.string() + ": its signature does not verify against the identity CA " + f.identity_ca.string() +
         " (signed by another CA, or altered)");
  const ASN1_TIME* next = X509_CRL_get0_nextUpdate(crl.get());
  out.crl_next_update = next ? asn1_to_time(next) : 0;
  if (now < asn1_to_time(X509_CRL_get0_lastUpdate(crl.get())))
    throw std::runtime_error(f.crl.string() + ": CRL not valid before " + format_utc(asn1_to_time(X509_CRL_get0_lastUpdate(crl.get()))) +
                             " (is this host's clock behind?)");
  if (next && now > out.crl_next_update)
    throw std::runtime_error(f.crl.string() + ": CRL expired on " + format_utc(out.crl_next_update) +
                             ", so every handshake would fail: renew it with `fdpe-swarm certs CONFIG DIR --renew-crl` "
                             "on the offline CA and deploy it");
  X509_REVOKED* rev = nullptr;
  if (X509_CRL_get0_by_cert(crl.get(), &rev, cert) == 1)
    throw std::runtime_error(f.certificate.string() + ": certificate revoked on " +
                             format_utc(asn1_to_time(X509_REVOKED_get0_revocationDate(rev))) + " (listed in " +
                             f.crl.string() + "); a new identity needs `fdpe-swarm certs CONFIG DIR --only <identity>`");
}

Checked check_files(const Files& f, std::time_t now, int domain) {
  for (const fs::path* p : {&f.identity_ca, &f.permissions_ca, &f.governance, &f.certificate, &f.private_key, &f.permissions})
    if (::access(p->c_str(), R_OK) != 0)
      throw std::runtime_error(p->string() + ": cannot read (" + std::strerror(errno) +
                               "); create the folder with `fdpe-swarm certs CONFIG DIR` (docs/security.md)");
  Checked out;
  const Cert ca = load_cert(f.identity_ca);
  const Cert cert = load_cert(f.certificate);
  {
    Bio b(BIO_new(BIO_s_mem()));
    X509_NAME_print_ex(b.get(), X509_get_subject_name(cert.get()), 0, XN_FLAG_RFC2253 & ~ASN1_STRFLGS_ESC_MSB);
    out.subject = bio_text(b.get());
  }
  const std::time_t nb = asn1_to_time(X509_get0_notBefore(cert.get()));
  out.not_after = asn1_to_time(X509_get0_notAfter(cert.get()));
  if (now < nb) throw std::runtime_error(f.certificate.string() + ": certificate not valid before " + format_utc(nb));
  if (now > out.not_after)
    throw std::runtime_error(f.certificate.string() + ": certificate expired on " + format_utc(out.not_after) +
                             "; renew it with `fdpe-swarm certs CONFIG DIR --only <identity>`");
  {
    Store store(X509_STORE_new());
    StoreCtx ctx(X509_STORE_CTX_new());
    if (!store || !ctx || X509_STORE_add_cert(store.get(), ca.get()) != 1 ||
        X509_STORE_CTX_init(ctx.get(), store.get(), cert.get(), nullptr) != 1)
      fail("cannot build a certificate store");
    X509_VERIFY_PARAM_set_time(X509_STORE_CTX_get0_param(ctx.get()), now);
    if (X509_verify_cert(ctx.get()) != 1)
      throw std::runtime_error(f.certificate.string() + ": does not verify against the identity CA " + f.identity_ca.string() +
                               " (" + X509_verify_cert_error_string(X509_STORE_CTX_get_error(ctx.get())) + ")");
  }
  if (!f.passphrase_file.empty()) {
    std::string pw = read_file(f.passphrase_file);
    pw = pw.substr(0, pw.find('\n'));  // the first line
    if (!pw.empty() && pw.back() == '\r') pw.pop_back();
    if (pw.empty()) throw std::runtime_error(f.passphrase_file.string() + ": the passphrase is empty");
    out.key_passphrase = std::move(pw);
  }
  const Key key = load_key(f.private_key, f.passphrase_file.empty() ? nullptr : &out.key_passphrase, f.passphrase_file.string());
  if (X509_check_private_key(cert.get(), key.get()) != 1)
    fail(f.private_key.string() + ": is not the key of " + f.certificate.string());
  struct stat st {};
  if (::stat(f.private_key.c_str(), &st) == 0 && (st.st_mode & 077) != 0)
    out.warnings.push_back(f.private_key.string() + " is readable by group or others (mode " +
                           [&] {
                             char m[8];
                             std::snprintf(m, sizeof m, "%04o", static_cast<unsigned>(st.st_mode & 07777));
                             return std::string(m);
                           }() +
                           "); chmod 600 it");
  std::error_code ec;
  if (fs::exists(f.crl, ec)) check_crl(f, ca.get(), cert.get(), now, out);
  const Cert pca = load_cert(f.permissions_ca);
  const std::string gov = smime_verify(f.governance, pca.get(), f.permissions_ca);
  if (domain >= 0 && gov.find("<id>" + std::to_string(domain) + "</id>") == std::string::npos)
    throw std::runtime_error(f.governance.string() + ": has no rule for DDS domain " + std::to_string(domain) +
                             " (written for another domain): run `fdpe-swarm certs CONFIG DIR` again for this config");
  const std::string perm = smime_verify(f.permissions, pca.get(), f.permissions_ca);
  if (perm.find("<subject_name>" + out.subject + "</subject_name>") == std::string::npos)
    throw std::runtime_error(f.permissions.string() + ": grants nothing to " + out.subject +
                             ", the subject of " + f.certificate.string() + " (the files of another identity?)");
  return out;
}
}  // namespace

}  // namespace fdpe::security
