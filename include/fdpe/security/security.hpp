#pragma once
// DDS-Security for a swarm (docs/security.md): the identities a swarm's participants hold, the
// governance and permissions documents derived from its topology, the certificates and signed
// documents `fdpe-swarm certs` writes (OpenSSL's libcrypto: ECDSA P-256 keys, X.509 v3
// certificates, S/MIME signatures), and the checks a participant runs on its files before Fast
// DDS sees them, so that a wrong file gives one line that names it.
//
// Folder layout (dds.security in the YAML points at DIR):
//   DIR/identity_ca.pem, DIR/permissions_ca.pem    the two CA certificates (public)
//   DIR/governance.p7s (+ governance.xml)          the domain's governance, signed
//   DIR/<identity>/cert.pem, key.pem (0600)        one identity per participant
//   DIR/<identity>/permissions.p7s (+ .xml)        its permissions, signed
//   DIR/identity_crl.pem                          revoked identities (once one is revoked)
// and, apart from what is deployed, the offline CA folder CA (default DIR-ca, mode 0700):
//   CA/identity_ca.key.pem, permissions_ca.key.pem (0600)  the CA keys: no process reads them
//   CA/issued.tsv, CA/revoked.tsv                  every certificate issued, and those revoked
// Identities: "agent-<k>" for agent k, "datagen", "monitor" (fdpe-monitor and the launcher's
// own status reader). Certificate subject "O=FDPE, CN=<identity>".
//
// Thread safety: every function is safe to call from several threads on distinct folders.
#include <ctime>
#include <filesystem>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/errors.hpp"

namespace fdpe::security {

inline constexpr const char* kDatagenIdentity = "datagen";
inline constexpr const char* kMonitorIdentity = "monitor";
/// "agent-<k>".
std::string agent_identity(int k);
/// Every identity of the swarm: agent-0 .. agent-<K-1>, datagen, monitor.
std::vector<std::string> identities(const config::Config& cfg);
/// The certificate subject in RFC 2253 form, as the permissions name it: "CN=<identity>,O=FDPE".
std::string subject_rfc2253(const std::string& identity);

/// A participant's files in a security folder.
struct Files {
  std::filesystem::path identity_ca, permissions_ca, governance;
  std::filesystem::path certificate, private_key, permissions;
  std::filesystem::path crl;  ///< identity_crl.pem: optional (used when present)
  /// The private key's passphrase (first line of the file); empty path = the key is not encrypted.
  std::filesystem::path passphrase_file;
};
/// Where a participant finds its key's passphrase: $FDPE_KEY_PASSPHRASE_FILE when set, else
/// $CREDENTIALS_DIRECTORY/fdpe-key-passphrase when it exists (systemd LoadCredential=), else "".
std::filesystem::path passphrase_file_from_environment();
/// The participant's private key handed over by systemd (LoadCredential=fdpe-key:PATH, which
/// `fdpe-swarm systemd` writes under security): $CREDENTIALS_DIRECTORY/fdpe-key when it exists,
/// else "" (the key of the identity folder is used).
std::filesystem::path key_credential_from_environment();
/// The files of `identity` under `dir` (paths only; nothing is read).
Files files_of(const std::filesystem::path& dir, const std::string& identity);

/// The governance document: the swarm's domain only; no unauthenticated participants; join
/// access control; discovery and liveliness encrypted; every fdpe_* topic with read and write
/// access control, its payload encrypted (data_protection_kind ENCRYPT) and every submessage of
/// its endpoints (DATA, HEARTBEAT, GAP, ACKNACK) signed with receiver-specific MACs
/// (metadata_protection_kind SIGN_WITH_ORIGIN_AUTHENTICATION), so that a neighbour that holds a
/// writer's key cannot forge that writer's submessages to another of its readers.
/// docs/security.md says why not rtps_protection_kind. Any other topic is denied.
std::string governance_xml(const config::Config& cfg);

/// The permissions of `identity` (one grant, default DENY), valid [not_before, not_after]:
///   agent-k:  publish fdpe_combine and fdpe_status in partition agent.<k>; subscribe
///             fdpe_combine in the partitions of k's neighbours, fdpe_trajectory and
///             fdpe_reference (default partition);
///   datagen:  publish fdpe_trajectory and fdpe_reference; subscribe fdpe_status (agent.*);
///   monitor:  subscribe fdpe_status (agent.*) and fdpe_reference; publish nothing.
/// `neighbours`: agent k's graph neighbours (ignored for datagen and monitor).
/// Throws std::invalid_argument for an identity that is none of identities(cfg).
std::string permissions_xml(const config::Config& cfg, const std::string& identity, const std::vector<int>& neighbours,
                            std::time_t not_before, std::time_t not_after);

struct GenerateOptions {
  long days = 365;            ///< validity of the issued certificates and permissions, from not_before
  std::time_t not_before = 0; ///< 0 = now (minus one hour for clocks a little behind)
  /// Issue only these identities (renewal of some robots, with the existing CAs); empty = all.
  std::vector<std::string> only;
  /// The offline CA folder (the CA keys and the records); empty = default_ca_dir(dir).
  std::filesystem::path ca_dir;
  /// Revoke every certificate ever issued to these identities and write the CRL; issues none.
  std::vector<std::string> revoke;
  /// Only re-sign the CRL with a new nextUpdate (the revocations stay); issues none.
  bool renew_crl = false;
  long crl_days = 30;  ///< the CRL's validity (its nextUpdate), from now
  /// Encrypt the identities' private keys with this passphrase (AES-256-CBC, PKCS#8); empty = not.
  std::string passphrase;
};
struct GenerateReport {
  bool created_cas = false;                  ///< false: the folder's CAs were reused
  std::filesystem::path ca_dir;              ///< the offline CA folder used
  std::vector<std::string> revoked;          ///< identities revoked by this run
  std::time_t crl_next_update = 0;           ///< when the CRL written must be renewed; 0 = none written
  std::vector<std::filesystem::path> written;
};
/// The offline CA folder's default: DIR's sibling "<DIR>-ca".
std::filesystem::path default_ca_dir(const std::filesystem::path& dir);
/// `fdpe-swarm certs`: writes the folder layout above for `cfg` into `dir` (created) and the CA
/// folder. The CAs (10 years) are created unless both exist already (certificates in `dir`,
/// keys in the CA folder), and then reused, so that certificates can be renewed one identity at
/// a time; the governance is rewritten and re-signed whenever identities are issued. Once any
/// identity is revoked, every run re-signs identity_crl.pem (nextUpdate = now + crl_days). Keys
/// are written with mode 0600 (the CA folder 0700). Refuses a `dir` that still holds the CA keys
/// in private/ (the older layout), naming the move. Throws std::runtime_error naming the file or
/// the OpenSSL step that failed, std::invalid_argument for an unknown identity or a days value
/// < 1.
GenerateReport generate(const config::Config& cfg, const std::filesystem::path& dir, const GenerateOptions& opts);

/// A participant's security files are missing, unreadable, expired, not yet valid, or signed by
/// another CA: a configuration error (services exit 2, so restart policies do not retry it).
class CredentialsError : public core::Error {
 public:
  using core::Error::Error;
};

/// What check_participant() found.
struct Checked {
  std::string subject;       ///< the certificate's subject, RFC 2253
  std::time_t not_after = 0;
  std::vector<std::string> warnings;  ///< e.g. a private key readable by group or others
  std::time_t crl_next_update = 0;    ///< the CRL's nextUpdate; 0 = no CRL
  std::string key_passphrase;         ///< read from Files::passphrase_file, for Fast DDS's PKI-DH `password`
};
/// Checks `f` before a participant is created, at time `now`: every file is readable; the
/// certificate parses, is within its validity and verifies against the identity CA; the key is
/// the certificate's; the governance and permissions verify (S/MIME) against the permissions
/// CA, and the governance has a rule for `domain` (unless < 0); a CRL, when present, verifies
/// against the identity CA, is current, and does not list the certificate. Throws
/// CredentialsError with one line naming the file and the reason, e.g.
/// "DIR/agent-3/cert.pem: certificate expired on 2020-01-02T00:00:00Z".
Checked check_participant(const Files& f, std::time_t now, int domain = -1);

/// "2020-01-02T00:00:00Z".
std::string format_utc(std::time_t t);

}  // namespace fdpe::security
